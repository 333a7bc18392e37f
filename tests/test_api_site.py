"""The API site's field tables (``docs/griffe_rst.py``, CONTRIBUTING.md "API reference"): every field of
every options model of a spec is shown with its description, whichever of the two ways it is described
in (``Field(..., description=...)`` or a ``#:`` comment above its declaration).

The renderer is loaded from ``docs/`` as mkdocs loads it, so these tests need the docs extra (Griffe).
"""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path
from typing import Any, ClassVar, Literal

import pytest
from pydantic import Field

from assistrl.algorithms import algorithm, algorithm_names
from assistrl.schedules.pbt_config import PBTConfig
from assistrl.spec.config import _OPTION_CLASSES, ExperimentConfig
from assistrl.spec.schedule import HandoverConfig, ScheduleSpec
from assistrl.validation import SpecModel

pytest.importorskip("griffe")  # the renderer's one dependency: pip install -e ".[docs]"

ROOT = Path(__file__).resolve().parents[1]


def _renderer() -> Any:
    spec = importlib.util.spec_from_file_location("griffe_rst", ROOT / "docs" / "griffe_rst.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


RENDERER = _renderer()


def spec_models() -> list[type]:
    """Every options model of a spec the package defines: the spec itself, its ``[pbt]`` and ``[handover]``
    tables, each built-in algorithm's table and each built-in schedule's options."""
    algos = [algorithm(name).config_class() for name in algorithm_names()]
    models = [ExperimentConfig, PBTConfig, HandoverConfig, *algos, *_OPTION_CLASSES.values()]
    return list(dict.fromkeys(m for m in models if m.__module__.startswith("assistrl.")))


def rendered_descriptions(model: type) -> dict[str, str]:
    """``{field: the description cell}`` of the table the site shows after ``model``'s docstring."""
    table = RENDERER.fields_table(f"{model.__module__}.{model.__qualname__}")
    out = {}
    for row in table.splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", row)]
        if len(cells) == 6 and cells[1].startswith("`"):
            out[cells[1].strip("`")] = cells[4]
    return out


#: the fields that have no description: the site shows an empty cell for each. A field described here
#: (a ``#:`` comment above its declaration, or ``Field(description=...)``) fails the test below until it
#: leaves this set, so the set holds exactly the undescribed fields.
UNDESCRIBED: dict[str, set[str]] = {}


def test_the_spec_models_include_every_algorithm_and_schedule_table():
    names = {m.__name__ for m in spec_models()}
    assert {"ExperimentConfig", "PPOConfig", "OffPolicyConfig", "PBTConfig", "PBTOptions", "AdaptiveOptions"} <= names


@pytest.mark.parametrize("model", spec_models(), ids=lambda m: m.__name__)
def test_every_field_of_a_spec_model_renders_with_its_description(model):
    rendered = rendered_descriptions(model)
    assert set(rendered) == {k for k in model.model_fields if not k.startswith("_")}
    empty = {name for name, text in rendered.items() if not text}
    assert empty == UNDESCRIBED.get(model.__name__, set()), (
        f"{model.__name__}: fields without a description on the site: {sorted(empty)}; give each a #: comment or "
        "a Field description (or, once described, remove it from UNDESCRIBED)")


def test_offpolicy_configs_hash_colon_comments_are_its_descriptions():
    rendered = rendered_descriptions(algorithm("td3").config_class())
    assert rendered["buffer_size"] == "replay capacity per member, in transitions"
    assert rendered["tau"] == "Polyak coefficient of the target networks"
    # a comment of several lines is one description
    assert rendered["replay_action"].startswith("the action replay stores with each transition")
    assert rendered["replay_action"].endswith("reads a recorded None as that same value")


class _Commented(SpecModel):
    """A model of the test's own: each way of describing a field."""

    #: above, on one line
    one: int = 1
    #: above,
    #: on two lines
    two: int = 2
    three: int = 3  #: after it, on its line
    # a plain comment is not a description
    four: int = 4
    five: int = Field(5, description="its Field description")
    #: a comment is read after a Field description only
    six: int = Field(6, description="the Field description wins")

    #: not a field: a class variable
    seven: ClassVar[int] = 7


class _Schedule(ScheduleSpec):
    schedule: Literal["commented-test"] = "commented-test"


def test_the_renderer_reads_field_descriptions_and_hash_colon_comments():
    assert RENDERER.field_descriptions(_Commented) == {
        "one": "above, on one line", "two": "above, on two lines", "three": "after it, on its line", "four": "",
        "five": "its Field description", "six": "the Field description wins"}


def test_a_field_redeclared_without_a_comment_keeps_its_bases_comment():
    text = RENDERER.field_descriptions(_Schedule)["schedule"]
    assert text.startswith("the schedule's name") and text == RENDERER.field_descriptions(ScheduleSpec)["schedule"]
