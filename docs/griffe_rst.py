"""A Griffe extension that turns the reStructuredText markup of assistrl's docstrings into Markdown.

The docstrings are Sphinx-style: their fields (``:param x:``, ``:return:``) are parsed by Griffe's
``sphinx`` parser (``docstring_style: sphinx`` in ``mkdocs.yml``), but mkdocstrings renders the rest of
the text as Markdown. This extension (``extensions`` of the python handler in ``mkdocs.yml``) rewrites
each docstring of a loaded package, before it is parsed, so that it renders as it reads:

- a doctest block (``>>>`` lines and their expected output, up to the next blank line) becomes a fenced
  ``pycon`` block, without its ``# doctest:`` directives;
- a simple table (``====  ====`` borders) becomes a Markdown table (an empty header row when it has
  none), or a fenced text block, as written, when a row does not fit its columns;
- a definition list (a term at the left margin, its definition indented below it) becomes a Markdown
  definition list (the ``def_list`` extension);
- the ``::`` that ends a paragraph before a literal block becomes ``:`` (the indented block is code in
  Markdown as it is);
- a role (``:class:`~assistrl.spec.config.ExperimentConfig```, ``:func:`run```) becomes a cross-reference when
  its target is an object of the loaded package, looked up from the docstring's scope outwards as
  Sphinx does, and inline code otherwise (``:func:`scipy.stats.bootstrap```). The reference is
  ``optional`` for mkdocs-autorefs: a target the site does not render (a private helper, a module
  outside ``docs/api/``) shows as code without a link.

In the modules given as ``google`` (``mkdocs.yml``), whose docstrings are Google-style (``Args:``,
``Returns:``), Griffe's ``google`` parser reads the fields instead, and an entry that names several
parameters or attributes (``low, high: ...``) becomes one entry per name with the same description.

A class that is a pydantic model (every options model of a spec: ``ExperimentConfig``, ``PPOConfig``,
``OffPolicyConfig``, ``PBTConfig``, the schedules' options) gets a table of its fields after its
docstring: each field's name, type, default and description, read from the imported class
(``model_fields``), so that ``train(**fields)`` and every ``[table]`` of a spec are documented where
the class is. A field is described in one of two ways, and the table reads both
(:func:`field_descriptions`): its ``Field(..., description=...)``, which ``assistrl train --help`` also
prints, or else a ``#:`` comment on the lines right above its declaration (``#: replay capacity`` over
``buffer_size: int = 1_000_000``), as Sphinx reads an attribute's comment.

Only the text that mkdocstrings renders changes; the sources and the doctests that pytest runs do not.
"""

from __future__ import annotations

import ast
import html
import inspect
import io
import re
import textwrap
import tokenize
from typing import Any

import griffe

#: ``:role:`target``` of Sphinx's Python domain (with or without the ``py:`` prefix)
ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|data|attr|exc|obj|const|type):`(?P<body>[^`]+)`")
#: ``title <target>`` inside a role
TITLED = re.compile(r"^(?P<title>.*?)\s*<(?P<target>[^<>]+)>$")
#: a border line of a simple table
BORDER = re.compile(r"^\s*=+(?:\s+=+)+\s*$")
#: a doctest directive comment at the end of a ``>>>`` line
DIRECTIVE = re.compile(r"\s*#\s*doctest:.*$")
#: a line that starts a construct other than a definition term
NOT_A_TERM = re.compile(r"^(?:>>>|\.\.\.|:|[-*+] |\d+[.)] |#|```)")
#: a section title of Google-style docstrings (assistrl.analysis), which the google parser reads itself
GOOGLE_SECTION = re.compile(
    r"^(?:Args|Arguments|Parameters|Params|Keyword Args|Keyword Arguments|Other Parameters|Returns?|Yields?|"
    r"Receives|Raises|Exceptions|Warns|Warnings?|Attributes|Examples?|Notes?|References|Todo):\s*$")

#: a Google-style section whose entries name parameters or attributes
JOINT_SECTION = re.compile(
    r"^\s*(?:Args|Arguments|Parameters|Params|Keyword Args|Keyword Arguments|Other Parameters|Attributes):\s*$")
#: an entry of such a section that names several of them: ``low, high: bootstrap CI bounds.``
JOINT_ENTRY = re.compile(r"^(?P<pad>\s+)(?P<names>\w+(?:\s*,\s*\w+)+)(?P<rest>(?:\s*\([^)]*\))?:(?:\s.*)?)$")


def indent_of(line: str) -> int:
    return len(line) - len(line.lstrip())


def fence_blocks(lines: list[str]) -> list[str]:
    """Doctest blocks and simple tables as fenced blocks; every other line as it is."""
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        pad = " " * indent_of(line)
        if line.lstrip().startswith(">>>"):
            end = i
            while end < len(lines) and lines[end].strip():
                end += 1
            block = [DIRECTIVE.sub("", text) for text in lines[i:end]]
            kind = "pycon"
        elif BORDER.match(line):
            end = i + 1
            while end < len(lines) and not (BORDER.match(lines[end])
                                            and (end + 1 == len(lines) or not lines[end + 1].strip())):
                end += 1
            end = min(end + 1, len(lines))
            block = lines[i:end]
            kind = "text"
        else:
            out.append(line)
            i += 1
            continue
        if out and out[-1].strip():
            out.append("")
        table = markdown_table(block) if kind == "text" else None
        out += [pad + row for row in table] if table else [pad + "```" + kind, *block, pad + "```"]
        if end < len(lines) and lines[end].strip():
            out.append("")
        i = end
    return out


def markdown_table(block: list[str]) -> list[str] | None:
    """A simple table (its lines, borders included) as a Markdown table, or None when a row does not fit
    its columns (a cell that runs into the next column's text)."""
    pad = indent_of(block[0])
    rows = [line[pad:] for line in block]
    starts = [m.start() for m in re.finditer(r"=+", rows[0])]
    cells: list[list[str]] = []
    header = 0
    for row in rows[1:-1]:
        if BORDER.match(row):
            header = len(cells)
            continue
        if not row.strip():
            continue
        cuts = [*starts[1:], max(len(row), starts[-1])]
        if any(0 < cut < len(row) and row[cut - 1] != " " and row[cut] != " " for cut in cuts[:-1]):
            return None
        parts = [row[start:cut].strip() for start, cut in zip(starts, cuts)]
        if cells and not parts[0]:
            cells[-1] = [f"{a} {b}".strip() for a, b in zip(cells[-1], parts)]
        else:
            cells.append(parts)
    if not cells or any("|" in re.sub(r"``.*?``|`[^`]*`", "", cell) for row in cells for cell in row):
        return None  # a pipe outside inline code would split a Markdown cell
    head, body = (cells[:header], cells[header:]) if header else ([[""] * len(starts)], cells)
    lines = ["| " + " | ".join(row) + " |" for row in head]
    lines.append("|" + " --- |" * len(starts))
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return lines


def definition_lists(lines: list[str]) -> list[str]:
    """``term`` at the left margin with its definition indented below it, as ``term`` / ``:   definition``."""
    out: list[str] = []
    in_fence = in_definition = first = False
    for i, line in enumerate(lines):
        if line.lstrip().startswith("```"):
            in_fence = not in_fence
        if in_fence or line.lstrip().startswith("```"):
            out.append(line)
            continue
        following = lines[i + 1] if i + 1 < len(lines) else ""
        starts_term = (line.strip() and indent_of(line) == 0 and following.strip() and indent_of(following) > 0
                       and not following.lstrip().startswith("```")
                       and not NOT_A_TERM.match(line) and not GOOGLE_SECTION.match(line)
                       and (i == 0 or not lines[i - 1].strip() or in_definition))
        if starts_term:
            if out and out[-1].strip():
                out.append("")
            out.append(line)
            in_definition = True
            first = True
            continue
        if in_definition and line.strip() and indent_of(line) > 0:
            out.append(":   " + line.strip() if first else line)
            first = False
            continue
        if in_definition and line.strip():
            in_definition = False
        out.append(line)
    return out


def joint_entries(text: str) -> str:
    """Google-style ``Args:`` and ``Attributes:`` entries that name several items (``low, high: ...``) as
    one entry per item, each with the whole description, for Griffe's ``google`` parser, which reads one
    name per entry (and checks each against the signature)."""
    lines = text.splitlines()
    out: list[str] = []
    section = -1  # the indentation of the entries of the current section, -1 outside one
    i = 0
    while i < len(lines):
        line = lines[i]
        if JOINT_SECTION.match(line):
            section = 0
            out.append(line)
            i += 1
            continue
        if section >= 0 and line.strip():
            if section == 0:
                section = indent_of(line)
            if indent_of(line) < section:
                section = -1
        entry = JOINT_ENTRY.match(line) if section >= 0 and indent_of(line) == section else None
        if entry is None:
            out.append(line)
            i += 1
            continue
        end = i + 1
        while end < len(lines) and (indent_of(lines[end]) > section or not lines[end].strip()):
            end += 1
        while end > i + 1 and not lines[end - 1].strip():
            end -= 1
        for name in entry["names"].split(","):
            out += [f"{entry['pad']}{name.strip()}{entry['rest']}", *lines[i + 1:end]]
        i = end
    return "\n".join(out)


def resolve(obj: griffe.Object, target: str) -> str | None:
    """The path of the object ``target`` names in ``obj``'s docstring, or None outside the loaded packages."""
    target = target.lstrip(".")
    scopes: list[griffe.Object] = []
    scope: griffe.Object | None = obj if obj.is_module or obj.is_class else obj.parent
    while scope is not None:
        scopes.append(scope)
        scope = scope.parent
    candidates = [f"{outer.path}.{target}" for outer in scopes] + [target]
    for path in candidates:
        top, _, rest = path.partition(".")
        try:
            found = obj.modules_collection[top]
            if rest:
                found = found[rest]
            return str(found.final_target.path if found.is_alias else found.path)
        except (KeyError, ValueError, griffe.AliasResolutionError, griffe.CyclicAliasError):
            continue
    return None


def roles(text: str, obj: griffe.Object) -> str:
    """Every role of ``text`` as an optional cross-reference, or as inline code when nothing loaded has its name."""

    def one(match: re.Match[str]) -> str:
        body = match["body"].strip()
        titled = TITLED.match(body)
        if titled:
            title, target = titled["title"], titled["target"]
        else:
            target = body.lstrip("!")
            title = target.lstrip("~").rsplit(".", 1)[-1] if target.startswith("~") else target.lstrip("~")
            target = target.lstrip("~")
        path = None if body.startswith("!") else resolve(obj, target)
        code = f"`` {title} ``" if "`" in title else f"`{title}`"
        if path is None:
            return code
        return f'<autoref identifier="{html.escape(path)}" optional>{code}</autoref>'

    return ROLE.sub(one, text)


def to_markdown(text: str, obj: griffe.Object) -> str:
    """The docstring ``text`` of ``obj`` with its reStructuredText constructs in Markdown (module docstring)."""
    lines = definition_lists(fence_blocks(text.splitlines()))
    out: list[str] = []
    in_fence = False
    for i, line in enumerate(lines):
        if line.lstrip().startswith("```"):
            in_fence = not in_fence
            out.append(line)
            continue
        if in_fence:
            out.append(line)
            continue
        if line.endswith("::") and (i + 1 == len(lines) or not lines[i + 1].strip()):
            line = line[:-2].rstrip() if line[:-2].endswith(" ") or not line[:-2].strip() else line[:-1]
        out.append(roles(line, obj))
    return "\n".join(out)


class RstMarkup(griffe.Extension):
    """Rewrites the docstrings of every loaded package with :func:`to_markdown`.

    :param google: the modules whose docstrings are Google-style (``Args:``, ``Returns:``), parsed with
        Griffe's ``google`` parser; every other docstring keeps the handler's ``docstring_style``
    """

    def __init__(self, google: list[str] | None = None) -> None:
        super().__init__()
        self.google = set(google or ())

    def on_package(self, *, pkg: griffe.Module, loader: griffe.GriffeLoader, **kwargs: Any) -> None:
        def visit(obj: griffe.Object) -> None:
            if obj.docstring is not None:
                obj.docstring.value = to_markdown(obj.docstring.value, obj)
                if obj.module.path in self.google:
                    obj.docstring.value = joint_entries(obj.docstring.value)
                    obj.docstring.parser = griffe.Parser.google
            if obj.is_class and obj.docstring is not None:
                table = fields_table(obj.path, obj)
                if table:
                    obj.docstring.value = _before_fields(obj.docstring.value, table)
            for member in obj.members.values():
                if not member.is_alias:
                    visit(member)

        visit(pkg)


def _model_class(path: str) -> Any:
    """The class at ``path`` (``package.module.Class``), imported, or None."""
    import importlib

    module, _, name = path.rpartition(".")
    try:
        return getattr(importlib.import_module(module), name, None)
    except Exception:  # a module that needs an optional dependency the docs build lacks
        return None


def _type_name(annotation: Any) -> str:
    text = getattr(annotation, "__name__", None) if isinstance(annotation, type) else None
    text = text or str(annotation).replace("typing.", "")
    return re.sub(r"<class '([\w.]+)'>", r"\1", text).replace("assistrl.", "")


def _comments(klass: type) -> dict[str, str]:
    """The ``#:`` comment of each field the body of ``klass`` itself declares (``name: type = ...``): the
    comment lines right above the declaration, joined, or else a ``#:`` comment at the end of its line."""
    try:
        source = textwrap.dedent("".join(inspect.getsourcelines(klass)[0]))
        tree = ast.parse(source)
        tokens = list(tokenize.generate_tokens(io.StringIO(source).readline))
    except (OSError, TypeError, SyntaxError, tokenize.TokenError):  # a built-in class, or no source
        return {}
    if not tree.body or not isinstance(tree.body[0], ast.ClassDef):
        return {}
    # line -> (the comment's text, whether the comment is the whole line)
    found = {t.start[0]: (t.string[2:].strip(), not t.line[:t.start[1]].strip())
             for t in tokens if t.type == tokenize.COMMENT and t.string.startswith("#:")}
    out: dict[str, str] = {}
    for stmt in tree.body[0].body:
        if not (isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)):
            continue
        above: list[str] = []
        line = stmt.lineno - 1
        while line in found and found[line][1]:
            above.insert(0, found[line][0])
            line -= 1
        after = found.get(stmt.end_lineno or stmt.lineno)
        text = " ".join(above) or (after[0] if after is not None and not after[1] else "")
        if text:
            out[stmt.target.id] = text
    return out


def field_descriptions(cls: Any) -> dict[str, str]:
    """Each field of the pydantic model ``cls`` (``model_fields``, its bases' included) with the description
    the site shows for it: its ``Field(..., description=...)``, else its ``#:`` comment in the nearest class
    of ``cls.__mro__`` whose body declares it with one, else ""."""
    comments: dict[str, str] = {}
    for klass in getattr(cls, "__mro__", ()):
        for name, text in _comments(klass).items():
            comments.setdefault(name, text)
    return {name: info.description or comments.get(name, "") for name, info in cls.model_fields.items()}


def fields_table(path: str, obj: griffe.Object | None = None) -> str:
    """A Markdown table of the fields of the pydantic model at ``path`` (name, type, default,
    description: :func:`field_descriptions`, its roles as cross-references from ``obj``'s scope when
    given), or "" when it is not one or has no field of its own to show."""
    cls = _model_class(path)
    fields = getattr(cls, "model_fields", None)
    if not isinstance(fields, dict) or not fields:
        return ""
    described = field_descriptions(cls)
    rows = ["**Fields** (a spec's keys; `train(**fields)`):", "", "| field | type | default | description |",
            "| --- | --- | --- | --- |"]
    for name, info in fields.items():
        if name.startswith("_"):
            continue
        default = "required" if info.is_required() else (
            "(computed)" if info.default_factory is not None else f"`{info.default!r}`")
        desc = described[name].replace("|", "\\|").replace("\n", " ")
        desc = roles(desc, obj) if obj is not None else desc
        kind = _type_name(info.annotation).replace(" | ", " or ").replace("|", " or ")  # no pipe in a cell
        rows.append(f"| `{name}` | `{kind}` | {default} | {desc} |")
    return "\n".join(rows)


def _before_fields(doc: str, table: str) -> str:
    """``doc`` with ``table`` before its Sphinx fields (``:param``), so that the table stays in the
    class's description."""
    m = re.search(r"^:(param|return|raises|ivar)", doc, flags=re.M)
    if m is None:
        return doc.rstrip() + "\n\n" + table + "\n"
    return doc[:m.start()].rstrip() + "\n\n" + table + "\n\n" + doc[m.start():]

