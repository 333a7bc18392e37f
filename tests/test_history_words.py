"""The project's text states what is and how each number was made (command, commit, date, machine), never
the story of its own writing. This test reads every text file a reader of the repository meets (the
sources, tests, docs, presets, benchmarks, examples, README, CONTRIBUTING, pyproject.toml and the CI
script) and fails on the words that narrate that story, naming file, line and word.

Scope: ``.py``, ``.md`` and ``.toml`` files under the folders below, plus the named top-level files.
Binary files, PNGs, CSV tables and JSON records are never read (none has one of those suffixes).
``docs/results/superseded/`` is read like the rest: it is an archive of runs whose preset has changed,
and its README describes those runs by the commit and trainer that made them, which needs no story.

Nothing passes by exception: a third-party name that contains a flagged word is written another way
(``preexec_fn=os.setsid`` for a new process group, ``ray_cluster`` for a running Ray instance).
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
    (r"\bi[s]sues?[ -]?#?\d+", "a numbered ticket of a tracker"),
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

_HISTORY = [(re.compile(p, re.IGNORECASE), why) for p, why in HISTORY_PATTERNS]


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
    :return: ``(word as written, what it narrates)`` for every match

    >>> [why for _, why in history_words("as decided in i" "ssue 14")]
    ['a numbered ticket of a tracker']
    >>> history_words("the reward is rounded to 2 places")
    []
    """
    return [(m.group(), why) for pattern, why in _HISTORY for m in pattern.finditer(line)]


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
    "proc = subprocess.Popen(cmd, preexec_fn=os.setsid)",
    "the reward is rounded to 2 places",
    "python benchmarks/update_threads.py --r" "ounds 3",
    "a re-r" "ound 2 of clipping",
])
def test_words_that_only_look_alike_pass(line):
    assert history_words(line) == []


def test_no_file_narrates_the_project_history():
    hits = []
    for path in text_files():
        text = path.read_text(encoding="utf-8")
        for number, line in enumerate(text.splitlines(), start=1):
            for word, why in history_words(line):
                hits.append(f"{path.relative_to(ROOT).as_posix()}:{number}: {word!r} ({why})")
    assert not hits, "text that narrates the project's history; state what is instead:\n" + "\n".join(hits)


def test_no_figure_note_narrates_the_project_history():
    """A committed figure's ``figure.json`` note says how its numbers were made; it is read as prose too."""
    import json

    notes = sorted((ROOT / "docs" / "results").rglob("figure.json"))
    assert notes, "no committed figure.json found"
    hits = []
    for path in notes:
        note = json.loads(path.read_text(encoding="utf-8")).get("note") or ""
        hits += [f"{path.relative_to(ROOT).as_posix()}: {word!r} ({why})" for word, why in history_words(note)]
    assert not hits, "figure notes that narrate the project's history:\n" + "\n".join(hits)
