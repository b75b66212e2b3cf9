"""Fixtures of the Go2 tests (MuJoCo is CPU-only here; everything is tiny)."""

from __future__ import annotations

import pytest

mujoco = pytest.importorskip("mujoco")


@pytest.fixture(scope="module")
def flat_model():
    """The Go2 on a ground plane."""
    from leap.go2.model import build_model

    return build_model()
