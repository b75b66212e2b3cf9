"""Taichi runtime behaviour: lazy initialisation, arch selection and errors, array kinds, ``out=`` buffers."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from leap.api import BackendError
from leap.backends.taichi import runtime


def _run(code: str, **env: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter (Taichi's arch is global per process)."""
    full_env = {k: v for k, v in os.environ.items() if k != runtime.ARCH_ENV}
    full_env.update(env)
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        env=full_env,
        timeout=120,
    )


def test_import_leap_does_not_import_taichi():
    """``import leap`` and using the NumPy backend never import Taichi."""
    proc = _run("""
        import sys, numpy as np, leap
        leap.get_backend('numpy').scene(np.zeros((1, 2, 2), np.float32), resolution=1.0)
        assert 'taichi' not in sys.modules, 'taichi was imported'
    """)
    assert proc.returncode == 0, proc.stderr


def test_import_backend_does_not_init_then_first_use_picks_cpu():
    """Importing the backend leaves Taichi uninitialised; the first NumPy call initialises ti.cpu."""
    proc = _run("""
        import numpy as np, leap
        from taichi.lang import impl
        from leap.backends.taichi import runtime
        b = leap.get_backend('taichi')
        assert impl.get_runtime().prog is None and runtime.current_arch() is None
        b.scene(np.zeros((1, 2, 2), np.float32), resolution=1.0)
        assert runtime.current_arch() == 'cpu' and impl.get_runtime().prog is not None
        print('ok')
    """)
    assert proc.returncode == 0 and "ok" in proc.stdout, proc.stderr


def test_invalid_forced_arch_is_a_clear_error():
    """An unknown LEAP_TAICHI_ARCH value is refused with a BackendError naming the variable."""
    proc = _run(
        """
        import numpy as np, leap
        try:
            leap.get_backend('taichi').scene(np.zeros((1, 2, 2), np.float32), resolution=1.0)
        except leap.BackendError as e:
            print('ERR', e)
    """,
        LEAP_TAICHI_ARCH="vulkan",
    )
    assert "ERR LEAP_TAICHI_ARCH must be one of ['cpu', 'cuda']" in proc.stdout, proc.stderr


def test_forced_cuda_without_cuda_says_so():
    """LEAP_TAICHI_ARCH=cuda on a machine without CUDA raises a BackendError that says CUDA is missing."""
    torch = pytest.importorskip("torch")
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    proc = _run(
        """
        import numpy as np, leap
        try:
            leap.get_backend('taichi').scene(np.zeros((1, 2, 2), np.float32), resolution=1.0)
        except leap.BackendError as e:
            print('ERR', e)
    """,
        LEAP_TAICHI_ARCH="cuda",
    )
    assert "ERR Taichi could not initialise on CUDA" in proc.stdout, proc.stdout + proc.stderr


def test_cuda_tensors_after_cpu_init_are_refused(tb, monkeypatch):
    """Once Taichi runs on the CPU, inputs that need CUDA raise a BackendError (one arch per process)."""
    tb.scene(np.zeros((1, 2, 2), np.float32), resolution=1.0)  # initialises ti.cpu
    assert runtime.current_arch() == "cpu"
    monkeypatch.setattr(runtime, "required_arch", lambda *arrays: "cuda")  # as for a CUDA tensor
    with pytest.raises(BackendError, match="already initialised on cpu"):
        runtime.ensure_arch(np.zeros(1))


def test_numpy_in_numpy_out(tb):
    """NumPy inputs give NumPy outputs of the documented dtypes, for every operation."""
    h = np.zeros((1, 4, 4), np.float32)
    scene = tb.scene(h, resolution=1.0)
    ranges, hit = tb.raycast(
        scene,
        np.zeros(2, np.int32),
        np.full((2, 3), 2.0, np.float32),
        np.tile(np.eye(3, dtype=np.float32), (2, 1, 1)),
        np.array([[0, 0, -1.0]], np.float32),
        np.zeros((2, 4), np.float32),
    )
    assert isinstance(ranges, np.ndarray) and ranges.dtype == np.float32 and ranges.shape == (2, 1)
    assert isinstance(hit, np.ndarray) and hit.dtype == np.bool_
    assert ranges.tolist() == [[2.0], [2.0]]
    phi = tb.eikonal(
        np.ones((1, 2, 2), np.float32),
        np.zeros((1, 2, 2, 2), np.float32),
        np.eye(2, dtype=bool)[None],
        resolution=1.0,
    )
    assert isinstance(phi, np.ndarray) and phi.dtype == np.float32


def test_torch_in_torch_out_matches_numpy(tb, rng):
    """CPU torch tensors give torch tensors on the same device, equal to the NumPy path."""
    torch = pytest.importorskip("torch")
    h = rng.uniform(0, 1, (1, 8, 8)).astype(np.float32)
    args = (
        np.zeros(2, np.int64),
        np.array([[0.2, 0.3, 1.5], [0.5, 0.1, 2.0]], np.float32),
        np.tile(np.eye(3, dtype=np.float32), (2, 1, 1)),
        (np.array([[1, 1, -1], [1, 0, -2]], np.float32) / np.sqrt([[3], [5]])).astype(np.float32),
        np.array([[0.5, 0.5, 1.0, 0.2], [0, 0, 0, 0]], np.float32),
    )
    want = tb.raycast(tb.scene(h, resolution=0.1), *args)
    scene_t = tb.scene(torch.from_numpy(h), resolution=0.1)
    got = tb.raycast(scene_t, *(torch.from_numpy(a) for a in args))
    assert all(isinstance(g, torch.Tensor) and g.device.type == "cpu" for g in got)
    assert got[0].dtype == torch.float32 and got[1].dtype == torch.bool
    np.testing.assert_array_equal(got[0].numpy(), want[0])
    np.testing.assert_array_equal(got[1].numpy(), want[1])

    cost = torch.ones((1, 3, 3))
    res = tb.eikonal_solve(
        cost, torch.zeros((1, 3, 3, 2)), torch.eye(3, dtype=torch.bool)[None], resolution=1.0
    )
    assert isinstance(res.phi, torch.Tensor) and isinstance(res.sweeps, np.ndarray)

    from leap import constants as C

    state = tb.belief_init(2, C.FINE, like=cost)
    xy = torch.tensor([[1.0, 1.0], [2.0, 2.0]])
    tb.belief_reset(state, torch.ones(2, dtype=torch.bool), xy)
    tb.belief_update(
        state,
        agent_xy=xy,
        points=torch.tensor([[[1.05, 1.05, 0.2]]] * 2),
        point_mask=torch.ones((2, 1), dtype=torch.bool),
        goal_points=torch.zeros((2, 0, 3)),
        goal_mask=torch.zeros((2, 0), dtype=torch.bool),
    )
    view = tb.belief_view(state, agent_xy=xy, yaw=torch.zeros(2), foot_z=torch.zeros(2))
    assert isinstance(view, torch.Tensor) and view.shape == (2, 5, 32, 32)
    assert float(state.stats[:, 0].sum()) == pytest.approx(2.0)


def test_out_buffers_are_filled_and_returned(tb):
    """Preallocated ``out`` buffers are written and returned, contiguous or not."""
    scene = tb.scene(np.zeros((1, 4, 4), np.float32), resolution=1.0)
    args = (
        np.zeros(2, np.int32),
        np.full((2, 3), 2.0, np.float32),
        np.tile(np.eye(3, dtype=np.float32), (2, 1, 1)),
        np.array([[0, 0, -1.0], [0, 0, 1.0]], np.float32),
        np.zeros((2, 4), np.float32),
    )
    ranges, hit = np.full((2, 2), -1.0, np.float32), np.ones((2, 2), bool)
    got = tb.raycast(scene, *args, out=(ranges, hit))
    assert got[0] is ranges and got[1] is hit
    assert ranges.tolist() == [[2.0, np.inf], [2.0, np.inf]] and not hit.any()
    # A non-contiguous (transposed) buffer is filled too.
    big = np.full((2, 2), -1.0, np.float32).T
    got = tb.raycast(scene, *args, out=(big, np.ones((2, 2), bool)))
    assert got[0] is big and big.tolist() == [[2.0, np.inf], [2.0, np.inf]]

    from leap import constants as C

    state = tb.belief_init(1, C.COARSE)
    tb.belief_reset(state, np.ones(1, bool), np.zeros((1, 2), np.float32))
    view = np.full((1, 5, 32, 32), -1.0, np.float32)
    assert (
        tb.belief_view(
            state,
            agent_xy=np.zeros((1, 2), np.float32),
            yaw=np.zeros(1, np.float32),
            foot_z=np.zeros(1, np.float32),
            out=view,
        )
        is view
    )
    assert (view[0, 1] == 1.0).all() and (view[0, [0, 2, 3, 4]] == 0.0).all()


def test_taichi_calls_leave_the_callers_denormals_alone():
    """Taichi's CPU runtime sets flush-to-zero on the calling thread; every backend call restores the
    caller's floating-point environment, so NumPy and torch keep denormals after Taichi ran."""
    import torch

    import leap
    from leap.camera import D435

    tiny = np.float32(1e-39)  # a float32 denormal
    be = leap.get_backend("taichi")
    scene = be.scene(np.zeros((1, 8, 8), np.float32), resolution=0.1)
    be.raycast(
        scene,
        np.zeros(1, np.int64),
        np.array([[0.4, 0.4, 0.5]], np.float32),
        np.eye(3, dtype=np.float32)[None],
        D435.directions()[:4],
        np.zeros((1, 4), np.float32),
    )
    assert tiny * np.float32(1.0) == tiny
    assert torch.tensor([1e-39]).mul(1.0).item() > 0.0
    with runtime.preserve_fp_env():
        pass  # the guard itself is a no-op on the environment
    assert tiny * np.float32(1.0) == tiny
