"""The ray-caster design IsaacLab uses, rebuilt with Warp: one BVH query per ray.

IsaacLab's ``RayCaster`` launches ``raycast_mesh_kernel`` (``isaaclab/utils/warp/kernels.py``): one
thread per ray, each calling ``wp.mesh_query_ray`` against a static triangle mesh of the whole
terrain (all sub-terrains laid out side by side in one mesh). This module reproduces that design on
our geometry, with the baseline given its fair best:

* one launch for all environments and rays, rays rotated inside the kernel (no (N·P, 3) world-
  direction buffer written by torch first, which IsaacLab does);
* the far clip (``max_range``) passed to the BVH query, so traversal stops early;
* the mesh and BVH built once, kernels warm (compiled and cached) before timing.

It returns ranges with the same meaning as ``leap.api.Backend.raycast`` (distance along the ray,
+inf for no hit within range), so its depths can be compared with ours ray by ray.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from leap.bench.meshes import column_mesh, concat_meshes, heightfield_mesh

MESH_KINDS = ("column", "heightfield")
"""'column': the exact column surface (§1); 'heightfield': IsaacLab's piecewise-linear triangulation."""

_KERNEL = None


def _kernel():
    global _KERNEL
    if _KERNEL is None:
        import warp as wp

        @wp.kernel(enable_backward=False)
        def bvh_raycast(
            mesh: wp.uint64,
            tile_offset: wp.array(dtype=wp.vec3),
            tile: wp.array(dtype=wp.int32),
            origins: wp.array(dtype=wp.vec3),
            rotations: wp.array(dtype=wp.mat33),
            directions: wp.array(dtype=wp.vec3),
            max_range: float,
            ranges: wp.array2d(dtype=float),
        ):
            n, p = wp.tid()
            start = origins[n] + tile_offset[tile[n]]
            d = rotations[n] * directions[p]
            q = wp.mesh_query_ray(mesh, start, d, max_range)
            if q.result:
                ranges[n, p] = q.t
            else:
                ranges[n, p] = wp.inf

        _KERNEL = bvh_raycast
    return _KERNEL


@dataclass(eq=False)
class MeshScene:
    """All tiles of a benchmark in one Warp mesh, tile t shifted by ``offsets[t]``."""

    mesh: object
    offsets: object  # wp.array(dtype=vec3), (T,)
    num_triangles: int
    kind: str
    device: str


def build_mesh_scene(
    heights: np.ndarray, resolution: float, *, kind: str = "column", device: str = "cpu", gap: float = 22.0
) -> MeshScene:
    """Lay T tiles out in a row (with ``gap`` metres between them) and build one BVH.

    Args:
        heights: Heights [m], shape (T, H, W), float32.
        resolution: Cell size [m].
        kind: 'column' (exact §1 surface) or 'heightfield' (IsaacLab triangulation).
        device: Warp device ('cpu', 'cuda:0').
        gap: Spacing between tiles [m]; larger than twice the 10 m range clip, so no ray reaches a
            neighbouring tile while the cameras stay over their own tile (the benchmark's poses do).
    """
    import warp as wp

    if kind not in MESH_KINDS:
        raise ValueError(f"kind must be one of {MESH_KINDS}, got {kind!r}")
    heights = np.asarray(heights)
    if heights.ndim != 3:
        raise ValueError(f"heights must have shape (T, H, W), got {heights.shape}")
    T, _, W = heights.shape
    pitch = W * resolution + gap
    offsets = np.array([[t * pitch, 0.0, 0.0] for t in range(T)], dtype=np.float32)
    make = column_mesh if kind == "column" else heightfield_mesh
    parts = [make(heights[t], resolution, offset=(float(offsets[t, 0]), 0.0)) for t in range(T)]
    verts, tris = concat_meshes(parts)
    mesh = wp.Mesh(
        points=wp.array(verts, dtype=wp.vec3, device=device),
        indices=wp.array(tris.ravel(), dtype=wp.int32, device=device),
    )
    return MeshScene(
        mesh=mesh,
        offsets=wp.array(offsets, dtype=wp.vec3, device=device),
        num_triangles=len(tris),
        kind=kind,
        device=device,
    )


def bvh_raycast(scene: MeshScene, tile, origins, rotations, directions, *, max_range: float, out=None):
    """One BVH query per ray; arguments as ``leap.api.Backend.raycast`` (torch tensors or NumPy).

    Returns:
        ranges (N, P) float32 (+inf = no hit within ``max_range``), of the input's kind.
    """
    import warp as wp

    is_torch = type(origins).__module__.startswith("torch")
    n, p = int(origins.shape[0]), int(directions.shape[0])
    if is_torch:
        import torch

        tile = tile.to(torch.int32)
        if out is None:
            out = torch.empty((n, p), dtype=torch.float32, device=origins.device)
        arrays = [
            wp.from_torch(x.contiguous(), dtype=dt)
            for x, dt in ((tile, wp.int32), (origins, wp.vec3), (rotations, wp.mat33), (directions, wp.vec3))
        ]
        out_wp = wp.from_torch(out)
        stream = wp.stream_from_torch(origins.device) if origins.is_cuda else None
    else:
        if out is None:
            out = np.empty((n, p), np.float32)
        arrays = [
            wp.array(np.ascontiguousarray(x), dtype=dt, device=scene.device)
            for x, dt in (
                (tile.astype(np.int32), wp.int32),
                (origins, wp.vec3),
                (rotations, wp.mat33),
                (directions, wp.vec3),
            )
        ]
        out_wp = wp.empty((n, p), dtype=float, device=scene.device)
        stream = None
    wp.launch(
        _kernel(),
        dim=(n, p),
        inputs=[scene.mesh.id, scene.offsets, *arrays, float(max_range), out_wp],
        device=scene.device,
        stream=stream,
    )
    if not is_torch:
        out[...] = out_wp.numpy()
    return out
