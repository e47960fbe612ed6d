"""Fixtures of the editing tests: the ShapeEditor of the session's tiny run (tests/conftest.py)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def tiny_editor(tiny_run):
    from editing.api import ShapeEditor

    editor = ShapeEditor.from_run(tiny_run, n_encode_points=1024)
    editor.run_dir = None  # the collection statistics of fit reports stay in memory: no test writes into the run
    return editor
