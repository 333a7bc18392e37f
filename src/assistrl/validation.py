"""The typed base of every part of the experiment spec, and the one-line messages of its errors.

Every part of a spec (:class:`~assistrl.spec.config.ExperimentConfig`, each schedule's options,
:class:`~assistrl.schedules.pbt_config.PBTConfig`, :class:`~assistrl.trainer.ppo.PPOConfig`,
:class:`~assistrl.trainer.offpolicy.OffPolicyConfig`) is a :class:`SpecModel`: a pydantic model
that refuses unknown keys and values of the wrong type (``strict``: the string ``"False"`` is not a
boolean, ``1.5`` is not an integer, but an integer is a fine float), and non-finite floats.
pydantic's own error text is written for developers; :func:`explain` turns the first error into
the line a user of the CLI or of a TOML file sees::

    ppo.learning_rate = -1 is not allowed: must be > 0
    unknown key(s) in [pbt]: ['hgih']; allowed: high, init_low, low, ...

The same types and the same one-line errors hold outside the spec: every number a function of the
package takes is checked by :func:`check_int` or :func:`check_real` (or tested by :func:`is_int` and
:func:`is_real`), and every alpha by :func:`check_alpha`. A boolean is never an integer and a string
never a number; a numpy scalar (``np.float32``, ``np.int64``, ...) is accepted wherever the Python
number is (a spec part turns numpy values into Python ones first, :func:`plain`)::

    population = True is not allowed: must be an integer >= 1
    alpha = nan is not allowed: must be a finite number >= 0

This module sits below everything that declares a spec part (it imports nothing of assistrl), so
``schedules/`` and ``trainer/`` can use it without knowing about experiments.
"""

from __future__ import annotations

import math
import numbers
import types
import typing
from collections.abc import Mapping
from typing import Any, Self

from pydantic import BaseModel, ConfigDict, ValidationError

__all__ = ["SpecError", "SpecModel", "check_alpha", "check_int", "check_real", "explain", "is_int", "is_real",
           "parse_cell", "plain", "toml_hint"]


# ------------------------------------------------------------------------------------------------
# numbers


def is_int(value: Any) -> bool:
    """Whether ``value`` is an integer: a Python or numpy integer, never a boolean.

    >>> import numpy as np
    >>> is_int(3), is_int(np.int64(3)), is_int(True), is_int(3.0), is_int("3")
    (True, True, False, False, False)
    """
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def is_real(value: Any) -> bool:
    """Whether ``value`` is a real number: a Python or numpy integer or float, never a boolean or a string.

    >>> import numpy as np
    >>> is_real(0.5), is_real(np.float32(0.5)), is_real(2), is_real(False), is_real("0.5")
    (True, True, True, False, False)
    """
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _bound(kind: str, minimum: float | None, maximum: float | None, low_open: bool, high_open: bool) -> str:
    """What is allowed, in words: ``an integer >= 1``, ``a finite number in (0, 1]``."""
    def show(x: float) -> str:
        return str(x) if isinstance(x, int) else f"{x:g}"

    if minimum is not None and maximum is not None:
        return f"{kind} in {'(' if low_open else '['}{show(minimum)}, {show(maximum)}{')' if high_open else ']'}"
    if minimum is not None:
        return f"{kind} {'>' if low_open else '>='} {show(minimum)}"
    if maximum is not None:
        return f"{kind} {'<' if high_open else '<='} {show(maximum)}"
    return kind


def _named(name: str, value: Any) -> str:
    """``name = value`` (a spec field, a parameter), or ``--flag value`` for a command-line flag."""
    return f"{name} {value!r}" if name.startswith("--") else f"{name} = {value!r}"


def check_int(name: str, value: Any, minimum: int | None = None, maximum: int | None = None) -> int:
    """``value`` as an int if it is an integer (:func:`is_int`) in ``[minimum, maximum]``.

    >>> check_int("population", 4)
    4
    >>> check_int("population", True, minimum=1)
    Traceback (most recent call last):
    ...
    assistrl.validation.SpecError: population = True is not allowed: must be an integer >= 1

    :param name: the value's name in the message (a command-line flag, ``--actors``, is written
        ``--actors 0``)
    :raises SpecError: (a ``ValueError``) one line: the name, the value and what is allowed
    """
    want = _bound("an integer", minimum, maximum, False, False)
    if not is_int(value):
        raise SpecError(f"{_named(name, value)} is not allowed: must be {want}{toml_hint(value, integer=True)}")
    v = int(value)
    if (minimum is not None and v < minimum) or (maximum is not None and v > maximum):
        raise SpecError(f"{_named(name, value)} is not allowed: must be {want}")
    return v


def check_real(name: str, value: Any, minimum: float | None = None, maximum: float | None = None,
               low_open: bool = False, high_open: bool = False, finite: bool = True, why: str = "") -> float:
    """``value`` as a float if it is a real number (:func:`is_real`), finite unless ``finite=False``, in
    the range the bounds give (``low_open``/``high_open``: the bound itself is excluded).

    >>> check_real("discount", 0.9, 0, 1, low_open=True)
    0.9
    >>> check_real("discount", "0.9", 0, 1, low_open=True)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    assistrl.validation.SpecError: discount = '0.9' is not allowed: must be a finite number in (0, 1] (a number, ...)

    :param name: the value's name in the message
    :param why: words added to the message after what is allowed (e.g. where a bound comes from)
    :raises SpecError: (a ``ValueError``) one line: the name, the value and what is allowed
    """
    want = _bound("a finite number" if finite else "a number", minimum, maximum, low_open, high_open) + why
    if not is_real(value):
        raise SpecError(f"{_named(name, value)} is not allowed: must be {want}{toml_hint(value)}")
    v = float(value)
    bad = (finite and not math.isfinite(v)) or math.isnan(v)
    if minimum is not None:
        bad = bad or (v <= minimum if low_open else v < minimum)
    if maximum is not None:
        bad = bad or (v >= maximum if high_open else v > maximum)
    if bad:
        raise SpecError(f"{_named(name, value)} is not allowed: must be {want}")
    return v


def check_alpha(value: Any, name: str = "alpha", maximum: float | None = None) -> float:
    """``value`` as a float if it is an assist level: a finite real number ``>= 0`` (and ``<= maximum``
    when given: an environment's ``Assist.max_alpha``).

    >>> check_alpha(0.1)
    0.1
    >>> check_alpha(-1)
    Traceback (most recent call last):
    ...
    assistrl.validation.SpecError: alpha = -1 is not allowed: must be a finite number >= 0
    """
    v = check_real(name, value, minimum=0)
    if maximum is not None and v > maximum:
        raise SpecError(f"{name} = {value!r} is not allowed: must be at most {maximum:g} for this environment "
                        "(its assist's max_alpha)")
    return v


def plain(value: Any) -> Any:
    """``value`` with numpy scalars and arrays made Python numbers and lists, through dicts, lists and
    tuples (a spec part validates Python values; :meth:`SpecModel.__init__` calls this).

    >>> import numpy as np
    >>> plain({"seed": np.int64(3), "alpha": np.array([0.5, 1.0], dtype=np.float32), "ok": np.bool_(True)})
    {'seed': 3, 'alpha': [0.5, 1.0], 'ok': True}
    """
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(plain(v) for v in value)
    if type(value).__module__ == "numpy" and hasattr(value, "tolist"):
        return value.tolist()
    return value


class SpecError(ValueError):
    """A spec value that is not allowed; the message is one line naming the field and what is allowed."""


class SpecModel(BaseModel):
    """A part of the spec: unknown keys refused, types strict, floats finite.

    Building one with keywords raises :class:`SpecError` (a ``ValueError``) with a one-line message;
    :meth:`from_dict` does the same for a table read from a file, with the table's name as prefix.
    """

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, arbitrary_types_allowed=False)

    #: the name of this part in messages (``ppo``, ``pbt``); empty for the top level
    _label: typing.ClassVar[str] = ""

    def __init__(self, **data: Any) -> None:
        data = {k: v if isinstance(v, BaseModel) else plain(v) for k, v in data.items()}
        try:
            super().__init__(**data)
        except ValidationError as exc:
            raise SpecError(explain(exc, type(self), self._prefix_for(data))) from None

    @classmethod
    def _prefix_for(cls, data: Any) -> str:
        return cls._label

    @classmethod
    def from_dict(cls, d: Any, label: str | None = None) -> Self:
        """Build from a table (a spec file's, or config.json's); a bad value raises :class:`SpecError`
        naming it as ``part.field`` (``ppo.learning_rate``).

        :param label: the table's name in the message when ``d`` is not a table at all
        """
        if not isinstance(d, dict):
            name = label if label is not None else cls._label
            raise SpecError(f"{name or 'the spec'} = {d!r} is not allowed: must be a table of fields")
        return cls(**d)  # pydantic validates through __init__, which words the errors

    # pydantic's BaseModel.validate is a deprecated classmethod; this one checks an instance again
    def validate(self) -> None:  # type: ignore[override]
        """Check again a value changed after construction (attributes are not validated on assignment)."""
        type(self).from_dict(self.model_dump())


def parse_cell(text: str | None) -> float:
    """One table cell as a float: empty, ``None``, ``nan``, ``none``, ``null`` or ``na`` (any case, any
    surrounding spaces) give NaN. The one rule for an empty cell, which ``results.csv``'s reader
    (:func:`assistrl.run.tables.parse_float`) and the lineage of a run (:mod:`assistrl.run.lineage`) share.

    >>> parse_cell(" 2.5 "), parse_cell(""), parse_cell("NaN"), parse_cell("null")
    (2.5, nan, nan, nan)

    :raises ValueError: the cell is text that is not a number
    """
    if text is None:
        return math.nan
    s = text.strip()
    if s == "" or s.lower() in {"nan", "none", "null", "na"}:
        return math.nan
    return float(s)


# ------------------------------------------------------------------------------------------------
# messages

_WANT = {
    "int_type": "must be an integer", "int_parsing": "must be an integer", "int_from_float": "must be an integer",
    "float_type": "must be a number", "float_parsing": "must be a number", "finite_number": "must be a finite number",
    "bool_type": "must be true or false", "bool_parsing": "must be true or false",
    "string_type": "must be a string", "list_type": "must be a list", "tuple_type": "must be a list",
    "dict_type": "must be a table", "model_type": "must be a table", "model_attributes_type": "must be a table",
    "none_required": "must be left out",
}


#: error types whose wording takes a value from the error's context: (template, context key)
_WANT_CTX = {
    "greater_than": ("must be > {}", "gt"), "greater_than_equal": ("must be >= {}", "ge"),
    "less_than": ("must be < {}", "lt"), "less_than_equal": ("must be <= {}", "le"),
    "literal_error": ("must be one of {}", "expected"),
    "too_short": ("must list at least {} value(s)", "min_length"),
    "too_long": ("must list at most {} value(s)", "max_length"),
}


def _want(err: Mapping[str, Any]) -> str:
    kind, ctx = err["type"], err.get("ctx") or {}
    if kind in _WANT:
        return _WANT[kind]
    if kind in _WANT_CTX:
        template, key = _WANT_CTX[kind]
        return template.format(ctx[key])
    return err["msg"][0].lower() + err["msg"][1:]


def toml_hint(value: Any, integer: bool = False) -> str:
    """What to type instead, when a ``--set`` or TOML value is a string that was meant as a number or a
    boolean (``integer``: the field wants an integer)."""
    if not isinstance(value, str):
        return ""
    if value in ("True", "False", "TRUE", "FALSE"):
        return f" (TOML writes booleans in lower case: {value.lower()})"
    try:
        number = float(value)
    except ValueError:
        return ""
    if value.strip().lstrip("+-").startswith("."):
        return f" (TOML numbers need a digit before the point: write {number!r})"
    if integer and number.is_integer():
        return f" (a number, written without quotes: {int(number)})"
    return f" (a number, written without quotes: {number!r})"


def _model_class(annotation: Any) -> Any:
    """The one BaseModel class an annotation stands for (through Optional and Annotated), else it."""
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    if typing.get_origin(annotation) is typing.Annotated:
        return _model_class(args[0])
    if typing.get_origin(annotation) in (typing.Union, types.UnionType) and len(args) == 1:
        return _model_class(args[0])
    return annotation


def _dotted(parts: list) -> str:
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


def _walk(model: Any, loc: list) -> tuple[list, Any]:
    """The names of ``loc`` as the spec spells them (the ``options`` field and the schedule union's tag
    left out: a schedule's options are flat in the spec), and the model owning the last part."""
    names: list = []
    cls, owner = model, None
    i = 0
    while i < len(loc):
        part = loc[i]
        owner = cls
        if part != "options":
            names.append(part)
        if isinstance(cls, type) and issubclass(cls, BaseModel) and part in cls.model_fields:
            ann = cls.model_fields[part].annotation
            members = _union_members(ann)
            if members and i + 1 < len(loc):
                cls = members.get(loc[i + 1])
                i += 2
                continue
            cls = _model_class(ann)
        else:
            cls = None
        i += 1
    return names, owner


def explain(exc: ValidationError, model: type | None = None, prefix: str = "") -> str:
    """The first error of ``exc`` as one line: ``name = value is not allowed: what is allowed``.

    :param model: the model that was validated (to name fields as the spec does, and to list the
        allowed keys when one is unknown)
    :param prefix: the name of the validated table in the spec (``ppo``), prepended to field names
    """
    err = exc.errors(include_url=False)[0]
    ctx = err.get("ctx") or {}
    if err["type"] == "value_error":  # raised by a validator, with the whole message
        return str(ctx.get("error") or err["msg"].removeprefix("Value error, "))
    names, owner = _walk(model, list(err["loc"]))
    head = [prefix] if prefix else []
    if err["type"] == "union_tag_invalid":
        given = err.get("input")
        tag = given.get("schedule", ctx.get("tag")) if isinstance(given, dict) else ctx.get("tag")
        return (f"{_dotted(head + names + ['schedule'])} = {tag!r} is not allowed: "
                f"must be one of {ctx.get('expected_tags')}")
    name = _dotted(head + names)
    if err["type"] == "extra_forbidden":
        table = _dotted(head + names[:-1])
        allowed = ""
        if isinstance(owner, type) and issubclass(owner, BaseModel):
            keys = owner.spec_keys() if hasattr(owner, "spec_keys") else list(owner.model_fields)
            allowed = f"; allowed: {', '.join(sorted(keys))}"
        return f"unknown key(s){f' in [{table}]' if table else ''}: [{names[-1]!r}]{allowed}"
    if err["type"] == "missing":
        field = owner.model_fields.get(names[-1]) if isinstance(owner, type) and issubclass(owner, BaseModel) \
            and names else None
        what = f" ({field.description})" if field is not None and field.description else ""
        return f"{name} is required{what}"
    value = err.get("input")
    hint = toml_hint(value, integer=err["type"] == "int_type") \
        if err["type"] in ("bool_type", "int_type", "float_type", "bool_parsing") else ""
    return f"{name} = {value!r} is not allowed: {_want(err)}{hint}"


def _union_members(annotation: Any) -> dict:
    """``{tag: class}`` of a discriminated union of models on ``schedule`` (the schedule options), else ``{}``."""
    if typing.get_origin(annotation) is typing.Annotated:
        annotation = typing.get_args(annotation)[0]
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) is not typing.Union or not all(
            isinstance(a, type) and issubclass(a, BaseModel) for a in args):
        return {}
    out = {}
    for a in args:
        field = a.model_fields.get("schedule")
        if field is not None:
            for tag in typing.get_args(field.annotation):
                out[tag] = a
    return out
