"""The project's text states what is and how each number was made (command, commit, date, machine), never
the story of its own writing. This test reads every text file a reader of the repository meets (the
sources, tests, docs, presets, benchmarks, examples, README, CONTRIBUTING, pyproject.toml and the CI
script) and fails on the words that narrate that story, naming file, line and word.

Scope: ``.py``, ``.md`` and ``.toml`` files under the folders below, plus the named top-level files.
Binary files, PNGs, CSV tables and JSON records are never read (none has one of those suffixes).
``docs/results/superseded/`` is read like the rest: it is an archive of runs whose preset has changed,
and its README describes those runs by the commit and trainer that made them, which needs no story.

Another project's issue tracker may be cited ("SB3's issue #933"): an issue reference passes when a
name from :data:`OTHER_PROJECTS` stands right before it. A few exact phrases are third-party names
that contain a flagged word; :data:`ALLOWED_PHRASES` lists each with its reason, and nothing else
passes.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("src", "tests", "docs", "benchmarks", "examples")
TOP_FILES = ("README.md", "CONTRIBUTING.md", "pyproject.toml", ".ci/run")
SUFFIXES = {".py", ".md", ".toml"}

#: (pattern, what it narrates); matched case-insensitively. Each pattern is written so that its own
#: source text does not match it (``s[e]ssion``), so this file passes its own scan.
HISTORY_PATTERNS: list[tuple[str, str]] = [
    (r"\bs[e]ssions?\b", "a working period of the project"),
    (r"\bi[s]sues?[ -]?#?\d+", "an issue of the project's own tracker"),
    (r"(?<!-)\br[o]und[ -]#?\d+", "a working round"),
    (r"\bu[n]til\s+this\s+version\b", "what the code did before"),
    (r"\bu[s]ed\s+to\s+[a-z]+", "what the code did before"),
    (r"\bk[e]pt\s+for\s+code\s+written\b", "why a name survives"),
    (r"\bfor\s+c[o]de\s+written\s+(?:when|before)\b", "why a name survives"),
    (r"\be[a]rlier\s+versions?\b", "what the code did before"),
    (r"\bf[i]xed\s+in\b", "when something was repaired or decided"),
    (r"\bw[a]s\s+fixed\b", "when something was repaired"),
    (r"\bw[e]\s+changed\b", "what was changed"),
]

#: Names of other projects whose issue numbers may be cited ("SB3's issue #933", "Gymnasium issue 1023").
OTHER_PROJECTS = ("SB3", "Stable-Baselines3", "Gymnasium", "gymnasium-robotics", "Ray", "PyTorch", "torch",
                  "MuJoCo", "CleanRL", "NumPy", "pandas", "pydantic", "EnvPool", "Box2D", "TensorBoard",
                  "matplotlib", "setuptools", "pytest")

#: Exact phrases that contain a flagged word but name something outside this project, with the reason.
ALLOWED_PHRASES: dict[str, str] = {
    "start_new_session": "the argument of Python's subprocess.Popen that runs setsid() in the child",
    "ray_session": "the test fixture holding a running Ray instance, named with Ray's own term for one",
    "Ray session": "Ray's own term for the processes that ray.init() starts",
}

_HISTORY = [(re.compile(p, re.IGNORECASE), why) for p, why in HISTORY_PATTERNS]
_ISSUE = _HISTORY[1][0]
_OTHER_PROJECT_BEFORE = re.compile(
    r"(?:" + "|".join(re.escape(n) for n in OTHER_PROJECTS) + r")(?:'s)?(?:\s+GitHub)?\s+$", re.IGNORECASE)
_ALLOWED = re.compile("|".join(re.escape(p) for p in ALLOWED_PHRASES))


def text_files() -> list[Path]:
    """Every file this test reads, in a stable order."""
    files = [ROOT / name for name in TOP_FILES if (ROOT / name).is_file()]
    for folder in FOLDERS:
        files += sorted(p for p in (ROOT / folder).rglob("*")
                        if p.is_file() and p.suffix in SUFFIXES and "__pycache__" not in p.parts)
    return files


def history_words(line: str) -> list[tuple[str, str]]:
    """The flagged words in one line, each with what it narrates.

    :param line: one line of text
    :return: ``(word as written, what it narrates)`` for every match outside an allowed phrase

    >>> history_words("the fix of SB3's issue #933 and Gymnasium issue 1023")
    []
    >>> [why for _, why in history_words("as decided in i" "ssue 14")]
    ["an issue of the project's own tracker"]
    """
    line = _ALLOWED.sub(lambda m: " " * len(m.group()), line)
    hits = []
    for pattern, why in _HISTORY:
        for m in pattern.finditer(line):
            if pattern is _ISSUE and _OTHER_PROJECT_BEFORE.search(line[:m.start()]):
                continue
            hits.append((m.group(), why))
    return hits


def test_the_scan_reads_every_kind_of_file():
    files = {p.relative_to(ROOT).as_posix() for p in text_files()}
    assert "README.md" in files and "tests/test_history_words.py" in files
    assert any(f.startswith("src/assistrl/presets/") and f.endswith(".toml") for f in files)
    assert any(f.startswith("docs/") and f.endswith(".md") for f in files)
    assert not any(f.endswith((".png", ".csv", ".json")) for f in files)


@pytest.mark.parametrize("line, word", [
    ("Measured in s" "ession 7 on the slow day", "s" "ession"),
    ("the rule of i" "ssue 16", "i" "ssue 16"),
    ("see i" "ssue-14 and", "i" "ssue-14"),
    ("i" "ssue #3 says", "i" "ssue #3"),
    ("at the end of r" "ound 1", "r" "ound 1"),
    ("r" "ound-2 streams", "r" "ound-2"),
    ("U" "ntil this version every iteration", "U" "ntil this version"),
    ("a population u" "sed to draw", "u" "sed to draw"),
    ("an alias k" "ept for c" "ode written when", "k" "ept for code written"),
    ("e" "arlier versions wrote", "e" "arlier versions"),
    ("the rule, f" "ixed in advance", "f" "ixed in"),
])
def test_each_history_word_is_found(line, word):
    assert word in [w for w, _ in history_words(line)]


@pytest.mark.parametrize("line", [
    "SB3's i" "ssue #933 describes the clipping",
    "Gymnasium i" "ssue 1023",
    "proc = subprocess.Popen(cmd, start_new_s" "ession=True)",
    "def test_x(ray_s" "ession, tmp_path):",
    "the reward is rounded to 2 places",
    "python benchmarks/update_threads.py --r" "ounds 3",
])
def test_a_named_other_project_and_the_allowed_phrases_pass(line):
    assert history_words(line) == []


def test_no_file_narrates_the_project_history():
    hits = []
    for path in text_files():
        text = path.read_text(encoding="utf-8")
        for number, line in enumerate(text.splitlines(), start=1):
            for word, why in history_words(line):
                hits.append(f"{path.relative_to(ROOT).as_posix()}:{number}: {word!r} ({why})")
    assert not hits, "text that narrates the project's history; state what is instead:\n" + "\n".join(hits)
