"""The Taichi backend: every LEAP operation as batched Taichi kernels, on CPU or CUDA.

One module per operation: :mod:`.raycast` (§7), :mod:`.eikonal` (§4), :mod:`.belief` (§8), and
:mod:`.runtime` (lazy ``ti.init``, arch selection, zero-copy array plumbing). Importing this
package imports Taichi but does not initialise it; the first operation does, on the arch its
inputs need (NumPy / CPU torch → ``ti.cpu``, CUDA torch → ``ti.cuda``; ``LEAP_TAICHI_ARCH``
forces one). NumPy in gives NumPy out; torch in gives torch out on the same device. Every entry point
restores the caller's floating-point environment, which Taichi's CPU runtime would otherwise
leave in flush-to-zero mode (:func:`.runtime.preserve_fp_env`). Design,
decisions and measurements: ``docs/backend-taichi.md``.
"""

from __future__ import annotations

import os

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")  # before Taichi is first imported

from leap.api import Backend, BeliefState, EikonalResult, Scene
from leap.backends.taichi import belief, eikonal, raycast, runtime
from leap.backends.taichi.raycast import DEFAULT_ACCEL, RaycastAccel

__all__ = ["RaycastAccel", "TaichiBackend"]


class TaichiBackend(Backend):
    """Taichi kernels for every operation (NumPy arrays or torch tensors, CPU or CUDA).

    Args:
        accel: Which conservative raycast acceleration maps scenes build (§7); the default is
            the configuration chosen by measurement (``docs/backend-taichi.md``). Results do
            not depend on it.
    """

    name = "taichi"
    accepts_torch = True

    def __init__(self, *, accel: RaycastAccel = DEFAULT_ACCEL) -> None:
        if not isinstance(accel, RaycastAccel):
            raise TypeError(f"accel must be a RaycastAccel, got {type(accel).__name__}")
        self.accel = accel

    @runtime.keeps_fp_env
    def _scene(self, heights, resolution) -> Scene:
        runtime.ensure_arch(heights)
        heights = runtime.contiguous(heights)
        return Scene(
            heights=heights,
            resolution=resolution,
            backend=self.name,
            accel=raycast.build_accel(heights, self.accel),
        )

    @runtime.keeps_fp_env
    def _raycast(self, scene, tile, origins, rotations, directions, goals, max_range, out):
        return raycast.raycast(scene, tile, origins, rotations, directions, goals, max_range, out)

    @runtime.keeps_fp_env
    def _eikonal(self, cost, slope, goal_mask, resolution, samples, tol, max_sweeps) -> EikonalResult:
        return eikonal.solve(
            cost, slope, goal_mask, resolution=resolution, samples=samples, tol=tol, max_sweeps=max_sweeps
        )

    @runtime.keeps_fp_env
    def _belief_reset(self, state: BeliefState, mask, agent_xy) -> None:
        belief.reset(state, mask, agent_xy)

    @runtime.keeps_fp_env
    def _belief_update(
        self, state: BeliefState, agent_xy, points, point_mask, goal_points, goal_mask
    ) -> None:
        belief.update(state, agent_xy, points, point_mask, goal_points, goal_mask)

    @runtime.keeps_fp_env
    def _belief_view(self, state: BeliefState, agent_xy, yaw, foot_z, out):
        return belief.view(state, agent_xy, yaw, foot_z, out)
