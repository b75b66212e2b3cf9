"""The Warp backend on CUDA: tensors stay on their device, torch's stream is used, CUDA graphs capture.

Skipped unless both torch and Warp see a CUDA device. Each test compares the CUDA result with the
same op on Warp's CPU device (the same float32 kernels; only FMA contraction may differ).
"""

from __future__ import annotations

import numpy as np
import pytest

import leap
from leap import constants as C
from leap.camera import D435

torch = pytest.importorskip("torch")


def _cuda_available() -> bool:
    if not torch.cuda.is_available():
        return False
    import warp as wp

    from leap.backends.warp import runtime as rt

    rt.ensure_init()
    return wp.is_cuda_available()


pytestmark = [
    pytest.mark.cuda,
    pytest.mark.skipif(not _cuda_available(), reason="needs CUDA in torch and Warp"),
]


def _raycast_inputs(rng, n=8):
    """A random 2-tile scene and n cameras looking around, as NumPy arrays."""
    h = (rng.random((2, 60, 90)) * 1.5).astype(np.float32)
    origins = np.concatenate([rng.uniform(0, 1, (n, 2)) * [9.0, 6.0], rng.uniform(1.0, 2.5, (n, 1))], 1)
    rotations = np.stack([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(n)])
    goals = np.concatenate([origins + rng.normal(0, 1.0, (n, 3)), np.full((n, 1), 0.5)], 1)
    f = np.float32
    return h, (
        rng.integers(0, 2, n),
        origins.astype(f),
        rotations.astype(f),
        D435.directions()[::5],
        goals.astype(f),
    )


def _cuda(x):
    return torch.from_numpy(np.ascontiguousarray(x)).cuda()


def _assert_ranges_close(got, want):
    fin = np.isfinite(want)
    np.testing.assert_array_equal(np.isfinite(got), fin)
    np.testing.assert_allclose(got[fin], want[fin], rtol=1e-5, atol=1e-5)


def test_raycast_cuda_in_cuda_out_matches_cpu(backend, rng):
    """CUDA tensors in give CUDA tensors out, equal to the CPU device's result."""
    h, rays = _raycast_inputs(rng)
    want_t, want_hit = backend.raycast(backend.scene(h, resolution=0.1), *rays, max_range=8.0)
    got_t, got_hit = backend.raycast(
        backend.scene(_cuda(h), resolution=0.1), *map(_cuda, rays), max_range=8.0
    )
    assert got_t.is_cuda and got_hit.is_cuda and got_hit.dtype == torch.bool
    _assert_ranges_close(got_t.cpu().numpy(), want_t)
    assert (got_hit.cpu().numpy() != want_hit).mean() < 1e-3  # a goal tie may flip under FMA


def test_raycast_on_a_side_stream(backend, rng):
    """Launched inside `torch.cuda.stream(s)`, the raycast orders with torch ops on that stream."""
    h, rays = _raycast_inputs(rng)
    want_t, _ = backend.raycast(backend.scene(h, resolution=0.1), *rays, max_range=8.0)
    scene = backend.scene(_cuda(h), resolution=0.1)
    rays_cuda = [_cuda(x) for x in rays]
    stream = torch.cuda.Stream()
    stream.wait_stream(torch.cuda.current_stream())
    with torch.cuda.stream(stream):
        origins = rays_cuda[1] * 1.0  # produced on the side stream, consumed by the raycast
        got_t, _ = backend.raycast(scene, rays_cuda[0], origins, *rays_cuda[2:], max_range=8.0)
        got = got_t * 1.0
    stream.synchronize()
    _assert_ranges_close(got.cpu().numpy(), want_t)


def test_raycast_and_belief_capture_in_a_cuda_graph(backend, rng):
    """raycast(out=…) and belief_update replay inside a torch CUDA graph with the eager results.

    The raycast is called through the kernel tier ``_raycast`` (arguments validated once, eagerly):
    the public method's range checks (``tile.min()``, the direction norms) read values back to the
    host, which a stream under capture does not allow.
    """
    h, rays = _raycast_inputs(rng)
    scene = backend.scene(_cuda(h), resolution=0.1)
    rays_cuda = [_cuda(x) for x in rays]
    n, p = len(rays[0]), len(rays[3])
    out = (torch.empty(n, p, device="cuda"), torch.empty(n, p, dtype=torch.bool, device="cuda"))
    state = backend.belief_init(n, C.FINE, like=rays_cuda[1])
    xy = rays_cuda[1][:, :2].contiguous()
    backend.belief_reset(state, torch.ones(n, dtype=torch.bool, device="cuda"), xy)
    points = torch.zeros(n, p, 3, device="cuda")
    gmask = torch.zeros(n, 0, dtype=torch.bool, device="cuda")
    gpts = torch.zeros(n, 0, 3, device="cuda")

    backend.raycast(scene, *rays_cuda, max_range=8.0, out=out)  # validates the arguments once

    def step():
        backend._raycast(scene, *rays_cuda, 8.0, out)
        points.copy_(rays_cuda[1][:, None, :])  # stand-in hit points: the camera positions
        backend.belief_update(
            state,
            agent_xy=xy,
            points=points,
            point_mask=torch.isfinite(out[0]),
            goal_points=gpts,
            goal_mask=gmask,
        )

    from leap._arrays import finite_checks

    with finite_checks(False):  # the finiteness checks synchronise; a captured step must not
        step()  # eager warm-up: compiles and loads the kernels before capture
        torch.cuda.synchronize()
        eager_ranges, eager_stats = out[0].clone(), state.stats.clone()
        backend.belief_reset(state, torch.ones(n, dtype=torch.bool, device="cuda"), xy)
        graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(graph):
            step()
        backend.belief_reset(state, torch.ones(n, dtype=torch.bool, device="cuda"), xy)
        graph.replay()
        torch.cuda.synchronize()
    assert torch.equal(out[0], eager_ranges)
    torch.testing.assert_close(state.stats, eager_stats, rtol=1e-6, atol=1e-6)


def test_eikonal_and_belief_view_match_cpu(backend, rng):
    """eikonal φ (and sweep counts) and the belief view on CUDA equal the CPU device's."""
    cost = (1 + rng.random((2, 20, 30))).astype(np.float32)
    cost[:, 5:15, 10] = np.inf
    slope = rng.normal(0, 0.5, (2, 20, 30, 2)).astype(np.float32)
    goal = np.zeros((2, 20, 30), bool)
    goal[:, 2, 2] = True
    want = backend.eikonal_solve(cost, slope, goal, resolution=0.1)
    got = backend.eikonal_solve(_cuda(cost), _cuda(slope), _cuda(goal), resolution=0.1)
    assert got.phi.is_cuda
    fin = np.isfinite(want.phi)
    np.testing.assert_array_equal(np.isfinite(got.phi.cpu().numpy()), fin)
    np.testing.assert_allclose(got.phi.cpu().numpy()[fin], want.phi[fin], rtol=1e-5, atol=1e-6)
    assert np.abs(got.sweeps - want.sweeps).max() <= 1  # the stopping sweep may differ at residual ≈ tol

    xy = rng.uniform(-2, 2, (3, 2)).astype(np.float32)
    pts = np.concatenate([xy[:, None] + rng.normal(0, 1, (3, 50, 2)), rng.normal(0, 1, (3, 50, 1))], 2)
    pts = pts.astype(np.float32)
    yaw, fz = rng.uniform(-3, 3, 3).astype(np.float32), rng.normal(0, 1, 3).astype(np.float32)
    views = []
    for conv in (np.asarray, _cuda):
        state = backend.belief_init(3, C.FINE, like=conv(xy))
        backend.belief_reset(state, conv(np.ones(3, bool)), conv(xy))
        backend.belief_update(
            state,
            agent_xy=conv(xy),
            points=conv(pts),
            point_mask=conv(np.ones((3, 50), bool)),
            goal_points=conv(pts[:, :4]),
            goal_mask=conv(np.ones((3, 4), bool)),
        )
        view = backend.belief_view(state, agent_xy=conv(xy), yaw=conv(yaw), foot_z=conv(fz))
        views.append(view.cpu().numpy() if hasattr(view, "cpu") else view)
    np.testing.assert_allclose(views[1], views[0], rtol=1e-5, atol=1e-5)


def test_registry_backend_is_the_same(backend):
    """get_backend('warp') is one instance, whatever the device of the data."""
    assert leap.get_backend("warp") is backend
