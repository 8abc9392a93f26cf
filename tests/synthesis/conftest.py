"""Fixtures shared by the preview tests: a stand-in head and a skip where rendering cannot start."""

from __future__ import annotations

import pytest

from db.errors import InputError
from db.layout import load_layout

PAPER56 = load_layout("paper56")


@pytest.fixture(scope="session")
def head():
    """A stand-in head mesh carrying the paper56 markers."""
    from synthesis.preview.standin import standin_head

    return standin_head(PAPER56.neutral_mm, PAPER56.names, grid=(100, 110))


@pytest.fixture(scope="session")
def rendering(head):
    """Skips the test where off-screen rendering cannot start, saying why."""
    from synthesis.preview.renderer import PreviewRenderer

    try:
        PreviewRenderer(None, head.neutral_mm, PAPER56.names, size=(64, 48)).close()
    except InputError as exc:
        pytest.skip(str(exc))
