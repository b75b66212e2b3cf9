"""Backend-specific behaviour of the Warp backend: lazy init, array kinds in = out, out= buffers, devices."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch

from leap import constants as C
from leap.api import BackendError, Scene
from leap.backends.warp import runtime as rt


def _run(code: str) -> str:
    return subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout


def test_import_leap_does_not_import_warp():
    """`import leap` and `import leap.api` leave Warp unimported."""
    out = _run(
        "import sys, leap, leap.api; print('warp' in sys.modules, 'leap.backends.warp' in sys.modules)"
    )
    assert out.split() == ["False", "False"]


def test_import_backend_does_not_initialise_warp():
    """Importing the backend package decorates kernels but neither calls wp.init() nor compiles."""
    out = _run(
        "import leap.backends.warp, warp._src.context as ctx\n"
        "print(ctx.runtime is None)\n"
        "import leap; leap.get_backend('warp'); print(ctx.runtime is None)\n"
        "from leap.backends.warp import runtime; runtime.ensure_init(); print(ctx.runtime is None)\n"
    )
    assert out.split() == ["True", "True", "False"]


def test_registry_name_and_torch(backend):
    """The registry hands out the Warp backend under 'warp', accepting torch tensors."""
    assert backend.name == "warp" and backend.accepts_torch


def _rays(lib):
    """One env over a flat tile at 0, camera at z = 1 looking straight down and along +x."""
    heights = np.zeros((1, 4, 4), np.float32)
    args = dict(
        tile=np.zeros(1, np.int32),
        origins=np.array([[0.5, 0.5, 1.0]], np.float32),
        rotations=np.eye(3, dtype=np.float32)[None],
        directions=np.array([[0, 0, -1], [1, 0, 0]], np.float32),
        goals=np.zeros((1, 4), np.float32),
    )
    if lib == "torch":
        heights = torch.from_numpy(heights)
        args = {k: torch.from_numpy(v) for k, v in args.items()}
    return heights, args


@pytest.mark.parametrize("lib", ["numpy", "torch"])
def test_raycast_kind_in_kind_out(backend, lib):
    """NumPy in gives NumPy out and CPU tensors in give CPU tensors out, with the same values."""
    heights, a = _rays(lib)
    scene = backend.scene(heights, resolution=0.25)
    assert isinstance(scene, Scene) and scene.backend == "warp"
    ranges, hit = backend.raycast(scene, a["tile"], a["origins"], a["rotations"], a["directions"], a["goals"])
    kind = np.ndarray if lib == "numpy" else torch.Tensor
    assert isinstance(ranges, kind) and isinstance(hit, kind)
    assert str(ranges.dtype).endswith("float32") and str(hit.dtype).endswith("bool")
    assert ranges[0, 0] == 1.0 and np.isinf(float(ranges[0, 1])) and not bool(hit.any())


@pytest.mark.parametrize("lib", ["numpy", "torch"])
def test_raycast_out_buffers_written_in_place(backend, lib):
    """out= buffers, also strided views, are filled in place and returned; neighbours stay untouched."""
    heights, a = _rays(lib)
    scene = backend.scene(heights, resolution=0.25)
    if lib == "numpy":
        big, big_hit = np.full((1, 4), -7.0, np.float32), np.ones((1, 4), bool)
    else:
        big, big_hit = torch.full((1, 4), -7.0), torch.ones((1, 4), dtype=torch.bool)
    out = (big[:, ::2], big_hit[:, ::2])
    got = backend.raycast(
        scene, a["tile"], a["origins"], a["rotations"], a["directions"], a["goals"], out=out
    )
    assert got[0] is out[0] and got[1] is out[1]
    assert float(big[0, 0]) == 1.0 and np.isinf(float(big[0, 2])) and not bool(big_hit[0, 0])
    assert float(big[0, 1]) == -7.0 and bool(big_hit[0, 1])  # the other strided half is untouched


def test_eikonal_and_belief_torch_in_torch_out(backend):
    """eikonal φ and the belief state/view stay torch tensors when given torch tensors."""
    cost = torch.ones(1, 3, 3)
    goal = torch.zeros(1, 3, 3, dtype=torch.bool)
    goal[0, 0, 0] = True
    res = backend.eikonal_solve(cost, torch.zeros(1, 3, 3, 2), goal, resolution=1.0)
    assert isinstance(res.phi, torch.Tensor) and res.phi.dtype == torch.float32
    assert isinstance(res.sweeps, np.ndarray) and res.sweeps.dtype == np.int64
    assert isinstance(res.residual, np.ndarray) and res.residual.dtype == np.float64

    xy = torch.zeros(2, 2)
    state = backend.belief_init(2, C.FINE, like=xy)
    backend.belief_reset(state, torch.ones(2, dtype=torch.bool), xy)
    assert isinstance(state.stats, torch.Tensor) and state.origin.dtype == torch.int32
    view = backend.belief_view(state, agent_xy=xy, yaw=torch.zeros(2), foot_z=torch.zeros(2))
    assert isinstance(view, torch.Tensor) and view.shape == (2, 5, 32, 32)
    out = torch.empty(2, 5, 32, 32)
    assert backend.belief_view(state, agent_xy=xy, yaw=torch.zeros(2), foot_z=torch.zeros(2), out=out) is out
    assert torch.equal(out, view)


def test_non_cpu_non_cuda_tensor_is_refused():
    """A tensor on a device that is neither CPU nor CUDA gets an error naming its device."""
    with pytest.raises(BackendError, match="meta"):
        rt.device_of(torch.empty(2, device="meta"))


def test_cuda_asked_without_cuda_says_so(monkeypatch):
    """A CUDA tensor without a CUDA device in Warp raises a BackendError that says CUDA is missing."""

    class FakeCudaTensor:
        device = torch.device("cuda", 0)

    monkeypatch.setattr(rt, "is_torch", lambda x: True)
    monkeypatch.setattr(rt.wp, "is_cuda_available", lambda: False)
    with pytest.raises(BackendError, match=r"cuda:0 asks for CUDA, but Warp found no CUDA device"):
        rt.device_of(FakeCudaTensor())


def test_mixed_numpy_and_torch_rejected(backend):
    """Mixing NumPy arrays and tensors in one call is refused at the API boundary."""
    heights, a = _rays("numpy")
    scene = backend.scene(heights, resolution=0.25)
    with pytest.raises(ValueError, match="all be NumPy arrays or all torch tensors"):
        backend.raycast(
            scene, a["tile"], torch.from_numpy(a["origins"]), a["rotations"], a["directions"], a["goals"]
        )
