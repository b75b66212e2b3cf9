"""Fixtures of the Warp backend tests (kernels run on Warp's CPU device here)."""

from __future__ import annotations

import pytest

pytest.importorskip("warp", reason="the Warp backend needs warp-lang (`pip install leap-nav[warp]`)")


@pytest.fixture(scope="session")
def backend():
    """The registered Warp backend (initialises Warp on first use)."""
    import leap

    return leap.get_backend("warp")
