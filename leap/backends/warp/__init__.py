"""The Warp backend: every LEAP operation as Warp kernels, on the CPU or a CUDA device.

One module per operation — :mod:`.raycast` (§7), :mod:`.eikonal` (§4), :mod:`.belief` (§8) — and
:mod:`.runtime` (lazy ``wp.init()``, device choice, zero-copy wrapping). Importing this package
imports Warp and decorates the kernels but neither initialises Warp nor compiles anything; that
happens on the first call (kernels compile on first launch and are cached on disk by Warp).

NumPy arrays and CPU tensors run on Warp's CPU device; CUDA tensors run on their own device, on
torch's current stream, and results come back as tensors on that device (no host round trip).
Design and measurements: ``docs/backend-warp.md``.
"""

from __future__ import annotations

from leap.api import Backend, BeliefState, EikonalResult, Scene
from leap.backends.warp import belief, eikonal, raycast

__all__ = ["WarpBackend"]


class WarpBackend(Backend):
    """LEAP operations in Warp (NumPy or torch in; the same kind, on the same device, out)."""

    name = "warp"
    accepts_torch = True
    cuda_graph_capturable = True  # launches on torch's stream (runtime.stream_scope), torch allocations

    def _scene(self, heights, resolution) -> Scene:
        return Scene(
            heights=heights, resolution=resolution, backend=self.name, accel=raycast.build_accel(heights)
        )

    def _raycast(self, scene, tile, origins, rotations, directions, goals, max_range, out):
        return raycast.raycast(
            scene.accel, scene.resolution, tile, origins, rotations, directions, goals, max_range, out
        )

    def _eikonal(self, cost, slope, goal_mask, resolution, samples, tol, max_sweeps) -> EikonalResult:
        return eikonal.solve(
            cost, slope, goal_mask, resolution=resolution, samples=samples, tol=tol, max_sweeps=max_sweeps
        )

    def _belief_reset(self, state: BeliefState, mask, agent_xy) -> None:
        belief.reset(state, mask, agent_xy)

    def _belief_update(
        self, state: BeliefState, agent_xy, points, point_mask, goal_points, goal_mask
    ) -> None:
        belief.update(state, agent_xy, points, point_mask, goal_points, goal_mask)

    def _belief_view(self, state: BeliefState, agent_xy, yaw, foot_z, out):
        return belief.view(state, agent_xy, yaw, foot_z, out)
