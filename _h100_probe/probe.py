"""Run the AOT-compiled Warp raycast cubin on a CUDA device without Warp (driver API via cuda.bindings)."""
import ctypes, sys, time, os
import numpy as np, torch
from cuda.bindings import driver as cu

here = os.path.dirname(os.path.abspath(__file__))
inp = np.load(os.path.join(here, "inputs.npz"))
ref = np.load(os.path.join(here, "ref64.npz"))
name = str(inp["name"])
torch.zeros(1, device="cuda")
print(torch.cuda.get_device_name(), flush=True)

def chk(res):
    err = res[0] if isinstance(res, tuple) else res
    if err != cu.CUresult.CUDA_SUCCESS:
        raise RuntimeError(str(err))
    return res[1:] if isinstance(res, tuple) and len(res) > 1 else None

chk(cu.cuInit(0))
names = open(os.path.join(here, "names.txt")).read().split()
variants = [("div", "raycast.cubin", name, False), ("shift", "raycast_shift.cubin", names[0], True),
            ("shift+fast_math", "raycast_shift_fast.cubin", names[1], True)]
fns = {}
for label, path, kname, _ in variants:
    mod, = chk(cu.cuModuleLoadData(open(os.path.join(here, path), "rb").read()))
    f, = chk(cu.cuModuleGetFunction(mod, kname.encode()))
    nreg = chk(cu.cuFuncGetAttribute(cu.CUfunction_attribute.CU_FUNC_ATTRIBUTE_NUM_REGS, f))
    fns[label] = f
    print(label, "registers/thread", nreg, flush=True)

class ArrayT(ctypes.Structure):
    _fields_ = [("data", ctypes.c_uint64), ("grad", ctypes.c_uint64), ("shape", ctypes.c_int32 * 4),
                ("strides", ctypes.c_int32 * 4), ("ndim", ctypes.c_uint16), ("flags", ctypes.c_uint16)]

class LB2(ctypes.Structure):
    _fields_ = [("shape", ctypes.c_uint32 * 2), ("size", ctypes.c_size_t), ("coord_mult", ctypes.c_size_t)]

def arr(t):
    a = ArrayT()
    a.data = t.data_ptr() if t.numel() else 0
    a.grad = 0
    a.ndim = t.dim()
    for i, (s, st) in enumerate(zip(t.shape, t.stride())):
        a.shape[i] = s
        a.strides[i] = st * t.element_size()
    a.flags = 0
    return a

def maxpool(h, b):  # (T, H, W) -> (T, ceil(H/b), ceil(W/b))
    t, hh, ww = h.shape
    hb, wb = -(-hh // b), -(-ww // b)
    p = np.full((t, hb * b, wb * b), -np.inf, np.float32)
    p[:, :hh, :ww] = h
    return p.reshape(t, hb, b, wb, b).max(axis=(2, 4))

heights = inp["heights"][None]
dirs = torch.from_numpy(inp["directions"]).cuda()
P = dirs.shape[0]
keep = []

def launch(fn, n, maps, block, ratio, out_r, out_h, stream, tpb=256):
    hts, c1, c2, tmax = maps
    H, W = heights.shape[1:]
    max_iter = 2 * (H + W + c1.shape[1] + c1.shape[2] + c2.shape[1] + c2.shape[2]) + 16
    lb = LB2(); lb.shape[0] = n; lb.shape[1] = P; lb.size = n * P; lb.coord_mult = 1
    args = [lb, arr(hts), arr(c1), arr(c2), arr(tmax), ctypes.c_int32(block), ctypes.c_int32(ratio),
            ctypes.c_float(1.0 / 0.025), ctypes.c_int32(max_iter), arr(tiles[:n]), arr(origins[:n]),
            arr(rots[:n]), arr(dirs), arr(goals[:n]), ctypes.c_float(10.0), arr(out_r), arr(out_h), arr(empty)]
    params = (ctypes.c_void_p * len(args))(*[ctypes.cast(ctypes.pointer(a), ctypes.c_void_p) for a in args])
    keep.append((args, params))
    grid = (n * P + tpb - 1) // tpb
    chk(cu.cuLaunchKernel(fn, grid, 1, 1, tpb, 1, 1, 0, stream, ctypes.addressof(params), 0))

origins = torch.from_numpy(inp["origins"]).cuda()
rots = torch.from_numpy(inp["rotations"]).cuda()
goals = torch.from_numpy(inp["goals"]).cuda()
N = origins.shape[0]
tiles = torch.zeros(N, dtype=torch.int32, device="cuda")
empty = torch.zeros((0, 0), dtype=torch.int32, device="cuda")
stream = cu.CUstream(torch.cuda.current_stream().cuda_stream)


for block, ratio in [(4, 4), (8, 1), (2, 4), (4, 8), (1, 1)]:
    c1 = maxpool(heights, block)
    c2 = maxpool(c1, ratio)
    maps = (torch.from_numpy(heights).cuda(), torch.from_numpy(c1).cuda(), torch.from_numpy(c2).cuda(),
            torch.from_numpy(c2.max(axis=(1, 2))).cuda())
    for label, _, _, logs in variants:
        fn = fns[label]
        a, b = (block.bit_length() - 1, ratio.bit_length() - 1) if logs else (block, ratio)
        r = torch.empty(N, P, device="cuda"); g = torch.empty(N, P, dtype=torch.uint8, device="cuda")
        launch(fn, 64, maps, a, b, r[:64], g[:64], stream)
        torch.cuda.synchronize()
        got = r[:64].cpu().numpy(); want = ref["ranges"]
        fin = np.isfinite(want)
        same_fin = (np.isfinite(got) == fin).mean()
        err = np.abs(np.where(fin, got, 0) - np.where(fin, want, 0)).max()
        ghit = (g[:64].cpu().numpy().astype(bool) == ref["hit"]).mean()
        res = []
        for n in (1024, 4096):
            for _ in range(3):
                launch(fn, n, maps, a, b, r, g, stream)
            e0, e1 = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
            reps = 20
            e0.record()
            for _ in range(reps):
                launch(fn, n, maps, a, b, r, g, stream)
            e1.record(); torch.cuda.synchronize()
            res.append((n, e0.elapsed_time(e1) / reps))
            keep.clear()
        print(f"{label:16s} B={block:2d} R={ratio}: vs CPU same hit/miss {same_fin:.6f}, max |dt| {err:.2e}, "
              f"goal agree {ghit:.6f}; " + ", ".join(f"{n} envs {ms:.3f} ms" for n, ms in res), flush=True)
