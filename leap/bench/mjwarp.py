"""MuJoCo Warp's batched ray casting as a third ``leap-bench raycast`` baseline.

``mujoco_warp.rays(m, d, pnt, vec, ..., rc)`` casts a (nworld, nray) batch of world-frame rays in
one launch. Given a render context ``rc`` (``mujoco_warp.create_render_context``) it runs the BVH
kernel: a per-world BVH over the geoms' bounding boxes, and for a height-field geom a
``wp.mesh_query_ray`` against a triangle mesh of the hfield that the render context builds once
(``bvh.build_hfield_bvh``: coplanar cells greedily merged, back faces culled). Without ``rc`` it
falls back to MuJoCo's prism test, which walks every cell of the ray's bounding rectangle —
thousands of cells per 10 m ray on a 640 × 400 map (≈ 140× slower on the CPU device, docs/benchmarks.md)
— so the BVH path is this baseline's fair best.

Layout, mirroring :mod:`leap.bench.baseline`: the T tiles of a benchmark are T hfield geoms side by
side in one static MuJoCo model (tile t shifted by ``t · (W·r + gap)`` along x), and every
environment is one MuJoCo world (``nworld = N``) whose P rays start at its camera. ``rays`` takes
world-frame origins and directions per ray, so a full depth pass is three launches: one that
writes the (N, P) origins and rotated directions (the API has no per-world camera transform), the
``rays`` launch, and an in-place pass that turns mujoco_warp's "−1 = no hit" into leap's ranges
(+inf for no hit within ``max_range``, as ``leap.api.Backend.raycast``). ``rays`` has no far
clip: traversal runs to MuJoCo's ``MJ_MAXVAL`` and hits beyond ``max_range`` are dropped
afterwards. :func:`cast` times the ``rays`` launch alone (the lower bound of this baseline).

Surface. The hfield follows ``leap.go2.model.build_model`` (docs/go2.md "Height field
convention"): vertex (row iy, col ix) at the cell centre ((ix + ½)·r, (iy + ½)·r), elevation
``min h + (max h − min h) · data`` with ``data`` stored as float32 in [0, 1], linear in between.
MuJoCo splits cell (r, c) along the diagonal (r, c)–(r+1, c+1), which is exactly
:func:`leap.bench.meshes.heightfield_mesh` (IsaacLab's triangulation at cell centres). So this
baseline sees the BVH-heightfield surface, not the column solid of §1, and its depths are checked
against the BVH heightfield baseline. Differences: the float32 normalisation of the elevations
(≈ 6e−8 · span), the greedy merge's planarity tolerance (1e−5 · span), rays slipping through
cracks along cell edges of the merged mesh (T-junctions; ≈ 1e−5 of the benchmark's rays, where
MuJoCo's CPU ``mj_ray`` agrees with the heightfield mesh), and back-face culling
(a camera below the piecewise-linear surface — possible next to a step higher than the 0.4 m camera
offset — sees through it here, while the BVH mesh reports the underside). The BVH path has no
hfield side walls or base (MuJoCo's CPU ``mj_ray`` has both): a ray leaving the tile misses, as
it does on the heightfield mesh.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from leap._arrays import to_numpy

_KERNELS: dict[str, object] = {}


def available() -> bool:
    """Whether ``mujoco_warp`` (and hence this baseline) can be imported."""
    try:
        import mujoco_warp  # noqa: F401
    except ImportError:
        return False
    return True


def _kernels() -> dict[str, object]:
    if not _KERNELS:
        import warp as wp

        @wp.kernel(enable_backward=False)
        def world_rays(
            tile_offset: wp.array(dtype=wp.vec3),
            tile: wp.array(dtype=wp.int32),
            origins: wp.array(dtype=wp.vec3),
            rotations: wp.array(dtype=wp.mat33),
            directions: wp.array(dtype=wp.vec3),
            pnt: wp.array2d(dtype=wp.vec3),
            vec: wp.array2d(dtype=wp.vec3),
        ):
            n, p = wp.tid()
            pnt[n, p] = origins[n] + tile_offset[tile[n]]
            vec[n, p] = rotations[n] * directions[p]

        @wp.kernel(enable_backward=False)
        def to_ranges(dist: wp.array2d(dtype=float), max_range: float):
            n, p = wp.tid()
            t = dist[n, p]
            if t < 0.0 or t > max_range:
                dist[n, p] = wp.inf

        _KERNELS["world_rays"] = world_rays
        _KERNELS["to_ranges"] = to_ranges
    return _KERNELS


def hfield_model(heights: np.ndarray, resolution: float, *, gap: float = 22.0, base: float = 1.0):
    """A static MuJoCo model of T hfield geoms laid out in a row (the BVH baseline's layout).

    Args:
        heights: Heights [m], shape (T, H, W) with H, W ≥ 2, finite; ``heights[t, iy, ix]``.
        resolution: Cell size r [m], > 0.
        gap: Spacing between tiles [m]; tile t's corner is at x = t · (W·r + gap), y = 0.
        base: Depth of each hfield's solid base below its lowest point [m], > 0 (MuJoCo needs
            one; the BVH ray path ignores it).

    Returns:
        (``mujoco.MjModel`` with geoms ``tile0`` … ``tile{T−1}``, tile corner offsets (T, 3) float32 [m]).
    """
    import mujoco

    h = np.asarray(heights, dtype=np.float64)
    if h.ndim != 3 or h.shape[1] < 2 or h.shape[2] < 2 or not np.isfinite(h).all():
        raise ValueError(f"heights must be a finite (T, H, W) array with H, W ≥ 2, got shape {h.shape}")
    if not (np.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution must be a finite number > 0 m, got {resolution}")
    if not (np.isfinite(gap) and gap >= 0):
        raise ValueError(f"gap must be a finite number ≥ 0 m, got {gap}")
    if not (np.isfinite(base) and base > 0):
        raise ValueError(f"base must be a finite number > 0 m, got {base}")
    T, H, W = h.shape
    r = float(resolution)
    pitch = W * r + gap
    offsets = np.array([[t * pitch, 0.0, 0.0] for t in range(T)], dtype=np.float32)
    spec = mujoco.MjSpec()
    for t in range(T):
        lo, hi = float(h[t].min()), float(h[t].max())
        span = max(hi - lo, 1e-6)  # MuJoCo needs an elevation range > 0; a flat tile stores data 0
        # docs/go2.md "Height field convention": vertices at cell centres, half-extents (W−1)·r/2.
        spec.add_hfield(
            name=f"tile{t}",
            size=[0.5 * (W - 1) * r, 0.5 * (H - 1) * r, span, base],
            nrow=H,
            ncol=W,
            userdata=((h[t] - lo) / span).astype(np.float32).ravel().tolist(),
        )
        spec.worldbody.add_geom(
            name=f"tile{t}",
            type=mujoco.mjtGeom.mjGEOM_HFIELD,
            hfieldname=f"tile{t}",
            pos=[float(offsets[t, 0]) + 0.5 * W * r, 0.5 * H * r, lo],
        )
    return spec.compile(), offsets


@dataclass(eq=False)
class MjWarpScene:
    """The hfield tiles on the Warp device, with N worlds and the ray buffers ``rays`` needs.

    Attributes:
        mjm: The host ``mujoco.MjModel`` (T hfield geoms).
        model, data, rc: ``mujoco_warp`` Model, Data (``nworld`` worlds) and RenderContext (BVHs).
        offsets: Tile corner offsets, ``wp.array(dtype=vec3)`` (T,) [m].
        nworld: Worlds = environments N (fixed when the scene is built).
        num_rays: Rays per world P (the buffers' width; fixed when the scene is built).
        pnt, vec: World-frame ray origins [m] and unit directions, ``wp.array2d(vec3)`` (N, P).
        geomid, normal: ``rays``'s other outputs, (N, P) int32 and vec3 (unused, but required).
        bodyexclude: (P,) int32, all −1 (no body excluded).
        num_triangles: Triangles in the render context's hfield meshes, all tiles.
        device: Warp device ('cpu', 'cuda:0').
    """

    mjm: object
    model: object
    data: object
    rc: object
    offsets: object
    nworld: int
    num_rays: int
    pnt: object
    vec: object
    geomid: object
    normal: object
    bodyexclude: object
    num_triangles: int
    device: str


def build_mjwarp_scene(
    heights: np.ndarray,
    resolution: float,
    *,
    num_envs: int,
    num_rays: int,
    device: str = "cpu",
    gap: float = 22.0,
) -> MjWarpScene:
    """Put the hfield model on ``device`` with one world per environment and build the render context.

    Args:
        heights: Heights [m], shape (T, H, W), H, W ≥ 2.
        resolution: Cell size [m].
        num_envs: Environments N ≥ 1 (MuJoCo worlds).
        num_rays: Rays per environment P ≥ 1.
        device: Warp device ('cpu', 'cuda:0').
        gap: Spacing between tiles [m], larger than twice the 10 m range clip (see
            :func:`leap.bench.baseline.build_mesh_scene`).
    """
    import mujoco
    import mujoco_warp as mjw
    import warp as wp

    if int(num_envs) != num_envs or num_envs < 1:
        raise ValueError(f"num_envs must be an integer ≥ 1, got {num_envs}")
    if int(num_rays) != num_rays or num_rays < 1:
        raise ValueError(f"num_rays must be an integer ≥ 1, got {num_rays}")
    n, p = int(num_envs), int(num_rays)
    mjm, offsets = hfield_model(heights, resolution, gap=gap)
    mjd = mujoco.MjData(mjm)
    mujoco.mj_forward(mjm, mjd)  # static geoms: geom_xpos / geom_xmat for every world
    with wp.ScopedDevice(device):
        model = mjw.put_model(mjm)
        data = mjw.put_data(mjm, mjd, nworld=n)
        rc = mjw.create_render_context(mjm, nworld=n, cam_active=[])
        tris = sum(int(mesh.indices.shape[0]) // 3 for mesh in rc.hfield_registry.values())
        return MjWarpScene(
            mjm=mjm,
            model=model,
            data=data,
            rc=rc,
            offsets=wp.array(offsets, dtype=wp.vec3),
            nworld=n,
            num_rays=p,
            pnt=wp.empty((n, p), dtype=wp.vec3),
            vec=wp.empty((n, p), dtype=wp.vec3),
            geomid=wp.empty((n, p), dtype=wp.int32),
            normal=wp.empty((n, p), dtype=wp.vec3),
            bodyexclude=wp.full(p, -1, dtype=wp.int32),
            num_triangles=tris,
            device=device,
        )


def _torch_stream(x):
    """Warp stream joining torch's current stream for a CUDA tensor, else None."""
    import warp as wp

    if type(x).__module__.startswith("torch") and x.is_cuda:
        return wp.stream_from_torch(x.device)
    return None


class _OnStream:
    """Run Warp launches on ``scene.device`` (and torch's stream, if any) without a cross-stream event."""

    def __init__(self, scene: MjWarpScene, stream) -> None:
        import warp as wp

        self._dev = wp.ScopedDevice(scene.device)
        # sync_enter=False: no event recorded on Warp's own stream (CUDA-graph capture, as in
        # leap/backends/warp/runtime.py).
        self._st = wp.ScopedStream(stream, sync_enter=False) if stream is not None else None

    def __enter__(self):
        self._dev.__enter__()
        if self._st is not None:
            self._st.__enter__()
        return self

    def __exit__(self, *exc):
        if self._st is not None:
            self._st.__exit__(*exc)
        self._dev.__exit__(*exc)


def _check_inputs(scene: MjWarpScene, tile, origins, rotations, directions, max_range: float) -> None:
    n, p = scene.nworld, scene.num_rays
    shapes = {
        "tile": (tuple(tile.shape), (n,)),
        "origins": (tuple(origins.shape), (n, 3)),
        "rotations": (tuple(rotations.shape), (n, 3, 3)),
        "directions": (tuple(directions.shape), (p, 3)),
    }
    for name, (got, want) in shapes.items():
        if got != want:
            raise ValueError(f"{name} must have shape {want} (the scene's N = {n}, P = {p}), got {got}")
    if not (np.isfinite(max_range) and max_range > 0):
        raise ValueError(f"max_range must be a finite number > 0 m, got {max_range}")
    if type(origins).__module__.startswith("torch"):
        want = "cpu" if scene.device.startswith("cpu") else "cuda"
        for name, x in (
            ("tile", tile),
            ("origins", origins),
            ("rotations", rotations),
            ("directions", directions),
        ):
            if x.device.type != want:
                raise ValueError(f"{name} must live on the scene's device {scene.device!r}, got {x.device}")
    num_tiles = int(scene.offsets.shape[0])
    if getattr(tile, "is_cuda", False):
        return  # reading a CUDA tensor's values would synchronise the device in the timed path
    t = to_numpy(tile)
    if t.size and (t.min() < 0 or t.max() >= num_tiles):
        raise ValueError(f"tile must hold indices in [0, {num_tiles}), got range [{t.min()}, {t.max()}]")


def set_rays(scene: MjWarpScene, tile, origins, rotations, directions) -> None:
    """Write the world-frame rays of all environments into ``scene.pnt`` / ``scene.vec`` (one launch).

    Args:
        tile: (N,) int tile index of each environment.
        origins: (N, 3) float32 camera positions in the tile's frame [m].
        rotations: (N, 3, 3) float32 camera-to-world rotations.
        directions: (P, 3) float32 unit ray directions in the camera frame.
        (torch tensors on the scene's device, or NumPy arrays for a CPU scene.)
    """
    import warp as wp

    if type(origins).__module__.startswith("torch"):
        import torch

        arrays = [
            wp.from_torch(x.contiguous(), dtype=dt)
            for x, dt in (
                (tile.to(torch.int32), wp.int32),
                (origins, wp.vec3),
                (rotations, wp.mat33),
                (directions, wp.vec3),
            )
        ]
    else:
        arrays = [
            wp.array(np.ascontiguousarray(x, dtype=npdt), dtype=dt, device=scene.device)
            for x, npdt, dt in (
                (tile, np.int32, wp.int32),
                (origins, np.float32, wp.vec3),
                (rotations, np.float32, wp.mat33),
                (directions, np.float32, wp.vec3),
            )
        ]
    with _OnStream(scene, _torch_stream(origins)):
        wp.launch(
            _kernels()["world_rays"],
            dim=(scene.nworld, scene.num_rays),
            inputs=[scene.offsets, *arrays, scene.pnt, scene.vec],
        )


def cast(scene: MjWarpScene, dist, *, stream=None) -> None:
    """The ``mujoco_warp.rays`` launch alone on the rays in the scene's buffers.

    Args:
        dist: ``wp.array2d(float)`` (N, P), written with mujoco_warp's distances (−1 = no hit).
        stream: Warp stream to launch on (None: the device's current stream).
    """
    import mujoco_warp as mjw
    from mujoco_warp._src.types import vec6  # rays' geomgroup type; all −1 = every group

    with _OnStream(scene, stream):
        mjw.rays(
            scene.model,
            scene.data,
            scene.pnt,
            scene.vec,
            vec6(-1.0, -1.0, -1.0, -1.0, -1.0, -1.0),
            True,  # flg_static: the terrain is static
            scene.bodyexclude,
            dist,
            scene.geomid,
            scene.normal,
            scene.rc,
        )


def mjwarp_raycast(scene: MjWarpScene, tile, origins, rotations, directions, *, max_range: float, out=None):
    """A full depth pass with ``mujoco_warp.rays``; arguments as ``leap.api.Backend.raycast``.

    Args:
        scene: From :func:`build_mjwarp_scene` with N environments and P rays.
        tile, origins, rotations, directions: As :func:`set_rays` (torch or NumPy).
        max_range: Far clip [m] (> 0); hits beyond it are reported as +inf.
        out: Optional (N, P) float32 output of the input's kind (torch: on the inputs' device).

    Returns:
        ranges (N, P) float32 [m] along each unit ray, +inf = no hit within ``max_range``.
    """
    import warp as wp

    _check_inputs(scene, tile, origins, rotations, directions, max_range)
    n, p = scene.nworld, scene.num_rays
    is_torch = type(origins).__module__.startswith("torch")
    if out is None:
        if is_torch:
            import torch

            out = torch.empty((n, p), dtype=torch.float32, device=origins.device)
        else:
            out = np.empty((n, p), np.float32)
    if tuple(out.shape) != (n, p) or str(out.dtype).rsplit(".", 1)[-1] != "float32":
        raise ValueError(f"out must be float32 of shape {(n, p)}, got {out.dtype} {tuple(out.shape)}")
    if is_torch:
        if not out.is_contiguous():
            raise ValueError("out must be a contiguous tensor (mujoco_warp writes it in place)")
        dist = wp.from_torch(out)
    else:
        dist = wp.empty((n, p), dtype=float, device=scene.device)
    set_rays(scene, tile, origins, rotations, directions)
    stream = _torch_stream(origins)
    cast(scene, dist, stream=stream)
    with _OnStream(scene, stream):
        wp.launch(_kernels()["to_ranges"], dim=(n, p), inputs=[dist, float(max_range)])
    if not is_torch:
        out[...] = dist.numpy()
    return out
