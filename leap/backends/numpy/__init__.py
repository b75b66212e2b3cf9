"""The NumPy reference backend: the definition of correctness, written to be read.

One module per operation: :mod:`.raycast` (§7), :mod:`.eikonal` (§4), :mod:`.belief` (§8).
It computes in float64 where that makes the reference clearer or exact, and returns float32.
"""

from __future__ import annotations

from leap.api import Backend, BeliefState, EikonalResult, Scene
from leap.backends.numpy import belief, eikonal, raycast


class NumpyBackend(Backend):
    """Reference implementation of every operation (NumPy in, NumPy out)."""

    name = "numpy"
    accepts_torch = False

    def _scene(self, heights, resolution) -> Scene:
        return Scene(
            heights=heights,
            resolution=resolution,
            backend=self.name,
            accel=raycast.build_accel(heights, resolution),
        )

    def _raycast(self, scene, tile, origins, rotations, directions, goals, max_range, out):
        ranges, hit = raycast.raycast(
            scene.heights,
            scene.accel,
            scene.resolution,
            tile,
            origins,
            rotations,
            directions,
            goals,
            max_range,
        )
        if out is not None:
            out[0][...] = ranges
            out[1][...] = hit
            return out
        return ranges, hit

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
        view = belief.view(state, agent_xy, yaw, foot_z)
        if out is not None:
            out[...] = view
            return out
        return view
