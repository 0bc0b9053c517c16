"""Shared fixtures: the shipped example mapping and edited copies of it."""

from __future__ import annotations

from pathlib import Path

import pytest

from dbc.mapped.check import load_mapping
from dbc.mapped.format import example_paths


@pytest.fixture(scope="session")
def example_mapping():
    """The resolved example mapping (dbc/examples/acme_edrive.toml)."""
    return load_mapping(example_paths()[0])


@pytest.fixture
def edited(tmp_path):
    """``edited(toml_edits, dbc_edits)``: the example copied to tmp_path with text edits.

    Each edit is ``(old, new)``; every ``old`` must occur in its file, so an edit that no
    longer applies fails loudly instead of testing nothing.
    """

    def make(toml_edits=(), dbc_edits=()) -> Path:
        for src, edits in zip(example_paths(), (toml_edits, dbc_edits)):
            text = Path(src).read_text(encoding="utf-8")
            for old, new in edits:
                assert old in text, f"edit {old!r} does not apply to {Path(src).name}"
                text = text.replace(old, new, 1)
            (tmp_path / Path(src).name).write_text(text, encoding="utf-8")
        return tmp_path / Path(example_paths()[0]).name

    return make
