"""The generated configuration reference lists every key with a note."""

import dataclasses
from pathlib import Path

import pytest

from emps_jax import config, reference

CLASSES = [*config.SECTIONS.values(), config.Block, config.Probe]


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_every_key_is_documented(cls):
    notes = reference.field_notes(cls)
    missing = [f.name for f in dataclasses.fields(cls) if not notes.get(f.name)]
    assert missing == [], f"add a comment to {cls.__name__}.{missing[0]} in config.py"


def test_reference_shows_each_key_with_its_default():
    text = reference.toml_reference()
    for name, cls in config.SECTIONS.items():
        assert f"## [{name}]" in text
        for f in dataclasses.fields(cls):
            if f.default is not dataclasses.MISSING:
                row = f"| `{f.name}` |"
                line = next(t for t in text.splitlines() if t.startswith(row))
                assert f"`{reference.toml_value(f.default)}`" in line
    assert "| `skin` | float | `0.6` | Verlet skin, in l0 |" in text


def test_committed_reference_is_fresh():
    """docs/configuration.md is the generated reference (regenerate with
    ``python -m emps_jax.reference > docs/configuration.md``)."""
    committed = Path(__file__).parent.parent / "docs" / "configuration.md"
    assert committed.read_text() == reference.toml_reference()
