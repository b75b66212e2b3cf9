"""The step's cost work (docs/environment.md "Step cost"): the step matches a recorded golden, and
its host syncs and op counts stay where they were cut to.

The golden holds, per step and array, the exact counts of boolean and integer arrays and of the
non-finite entries of float arrays, and the sum and absolute sum of the finite float entries.
Counts must match exactly; sums within ``RTOL`` (relative to the absolute sum): float results may
differ in the last bits across CPUs, BLAS and backend versions, while a change of behaviour moves
them far more. Re-record the golden only for an intended behaviour change:
``python tests/learn/env/test_step_cost.py --record``.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))
from envtools import flat_heights, paint, solved_tile

from leap._arrays import finite_checks
from leap.bench.step import count_ops, count_step_ops
from leap.learn.env import NavEnv, TilePool, cpu_test_config

GOLDEN = Path(__file__).with_name("step_golden.json")
CASES = ("numpy/active", "warp/active", "warp/sweep")
STEPS = 20
N = 8
RTOL = 1e-4
"""Tolerance of the golden's float sums, relative to the array's absolute sum (module docstring)."""


def _tiles():
    """The conftest's flat, pillar and platform tiles (rebuilt here so the recorder runs standalone)."""
    flat = solved_tile(flat_heights(), goal_xy=(3.5, 1.5), chain=[(0.5, 1.5), (3.5, 1.5)])
    h = flat_heights()
    paint(h, 2.0, 2.6, 1.2, 1.8, 1.0)
    pillar = solved_tile(h, goal_xy=(3.5, 2.7), chain=[(0.5, 1.5), (1.5, 2.6), (3.5, 2.7)], seed=3)
    h = flat_heights()
    paint(h, 0.0, 2.5, 0.0, 3.0, 0.5)
    plat = solved_tile(h, goal_xy=(1.0, 1.5), chain=[(2.0, 1.5), (1.0, 1.5)], family="islands", seed=7)
    return [flat, pillar, plat]


def _summary(t: torch.Tensor) -> list:
    """[count or sum, abs-sum, +inf, −inf, NaN] of one array (counts alone for bool and int arrays)."""
    a = t.detach().cpu().double()
    if not t.is_floating_point():
        return [float(a.sum())]
    finite = torch.isfinite(a)
    x = torch.where(finite, a, 0.0)
    return [
        float(x.sum()),
        float(x.abs().sum()),
        int((a == float("inf")).sum()),
        int((a == -float("inf")).sum()),
        int(a.isnan().sum()),
    ]


def _step_summaries(obs, rew, term, trunc, info) -> dict[str, list]:
    rec = {f"obs/{k}": _summary(v) for k, v in obs.items()}
    rec.update(reward=_summary(rew), terminated=_summary(term), truncated=_summary(trunc))
    for k, v in info.items():
        if k == "final_obs":
            rec.update({f"final_obs/{kk}": _summary(vv) for kk, vv in v.items()})
        else:
            rec[f"info/{k}"] = _summary(v)
    return rec


def _mismatch(got: list, want: list) -> bool:
    if len(got) != len(want):
        return True
    if len(want) == 1:
        return got != want
    total, scale = want[0], want[1]
    return (
        abs(got[0] - total) > RTOL * max(scale, 1e-12)
        or abs(got[1] - scale) > RTOL * max(scale, 1e-12)
        or got[2:] != want[2:]
    )


def rollout(case: str, tiles=None) -> dict:
    """Summaries (:func:`_summary`) of ``reset`` and 20 steps of an 8-env NavEnv with fixed seed and actions.

    Forward-biased random actions at difficulty 0.5 give successes, falls (off the platform and
    out of the tile) and, with four budgets cut short after the reset, timeouts — so the in-place
    resets run on several steps with different subsets. Returns {"records": [per step, {array name:
    summary}], "events": counts}.
    """
    backend, variant = case.split("/")
    pool = TilePool.from_tiles(tiles or _tiles(), backend=backend)
    env = NavEnv(cpu_test_config(num_envs=N, variant=variant, initial_difficulty=0.5), pool, seed=5)
    g = torch.Generator().manual_seed(11)
    records = [{f"obs/{k}": _summary(v) for k, v in env.reset().items()}]
    env.budget[:4] = torch.tensor([3, 5, 8, 13])
    events = dict(success=0, fall=0, timeout=0)
    for _ in range(STEPS):
        a = 2.0 * torch.randn(N, 4, generator=g)
        a[:, 0] = a[:, 0].abs() + 1.0
        out = env.step(a)
        records.append(_step_summaries(*out))
        for k in events:
            events[k] += int(out[4][k].sum())
    return {"records": records, "events": events}


def _have(backend: str) -> bool:
    try:
        import leap

        leap.get_backend(backend)
    except Exception:
        return False
    return True


@pytest.fixture(scope="module")
def golden() -> dict:
    return json.loads(GOLDEN.read_text())


@pytest.mark.parametrize("case", CASES)
def test_step_matches_the_recorded_golden(case, golden, flat_tile, pillar_tile, platform_tile):
    """Observations, rewards, terminations and every info entry of 20 steps match the golden (exact
    counts, float sums within RTOL)."""
    if not _have(case.split("/")[0]):
        pytest.skip(f"backend {case} unavailable")
    got = rollout(case, [flat_tile, pillar_tile, platform_tile])
    want = golden[case]
    assert got["events"] == want["events"]
    assert all(v > 0 for v in want["events"].values())  # every kind of episode end is exercised
    assert len(got["records"]) == len(want["records"])
    bad = [
        (i, k)
        for i, (g, w) in enumerate(zip(got["records"], want["records"], strict=True))
        for k in sorted(set(g) | set(w))
        if k not in g or k not in w or _mismatch(g[k], w[k])
    ]
    assert not bad, (
        f"differs at (step, array) {bad[:6]}: got {[got['records'][i].get(k) for i, k in bad[:2]]}"
    )


def _warm_env(n: int, backend: str, tiles, *, variant: str = "active") -> NavEnv:
    pool = TilePool.from_tiles(tiles, backend=backend)
    env = NavEnv(cpu_test_config(num_envs=n, variant=variant, initial_difficulty=0.5), pool, seed=0)
    env.reset()
    env.step(torch.zeros(n, 4))
    return env


@pytest.mark.parametrize("variant", ["active", "sweep", "passive"])
def test_a_step_without_resets_syncs_once(variant, flat_tile, pillar_tile):
    """A step where no episode ends has one host sync, the read of the done indices, and no other
    (no scalar read, boolean mask or host-to-device constant)."""
    backend = "warp" if _have("warp") else "numpy"
    env = _warm_env(3, backend, [flat_tile, pillar_tile], variant=variant)
    with finite_checks(False):  # the action check at the boundary reads every element (one sync)
        out, ops = count_step_ops(env, torch.zeros(3, 4))
    assert not out[4]["done"].any()
    assert dict(ops.sync_sites) == {f"learn/env/env.py:{_done_read_line()} aten.nonzero": 1}, ops.table()
    assert not any(phase == "reset" for phase, _ in ops.ops)


def test_a_step_with_resets_syncs_once(flat_tile, pillar_tile):
    """A step where episodes end syncs once too: the done indices serve the subset re-render."""
    backend = "warp" if _have("warp") else "numpy"
    env = _warm_env(4, backend, [flat_tile, pillar_tile])
    env.budget = env.t + torch.tensor([1, 5, 1, 5])  # envs 0 and 2 time out on the next step
    with finite_checks(False):
        out, ops = count_step_ops(env, torch.zeros(4, 4))
    assert out[4]["timeout"].tolist() == [True, False, True, False]
    assert ops.total_syncs == 1, ops.table()
    assert sum(v for (phase, _), v in ops.ops.items() if phase == "reset") > 0


def _done_read_line() -> int:
    import inspect

    import leap.learn.env.env as env_module

    lines, start = inspect.getsourcelines(env_module.NavEnv._step)
    return start + next(i for i, line in enumerate(lines) if "done.nonzero()" in line)


def test_op_count_does_not_grow_with_the_number_of_envs(flat_tile, pillar_tile):
    """The step launches the same ops at N = 2 and N = 5: no per-environment Python loop."""
    backend = "warp" if _have("warp") else "numpy"
    totals = []
    for n in (2, 5):
        env = _warm_env(n, backend, [flat_tile, pillar_tile])
        with finite_checks(False):
            _, ops = count_step_ops(env, torch.zeros(n, 4))
        totals.append(ops.total_ops)
    assert totals[0] == totals[1]


def test_counter_flags_host_syncs_and_skips_views():
    """item(), nonzero, x[mask] and new_tensor(list) count as syncs; a reshape is a view, no op."""
    x = torch.arange(6.0)

    def body():
        y = x.reshape(2, 3)  # view
        z = y * 2  # one op
        float(z[0, 0])  # _local_scalar_dense
        (z > 3).nonzero()  # nonzero
        z[z > 3]  # boolean index (+ the comparison op)
        z.new_tensor([1.0, 2.0])  # host-to-device constant on a GPU
        z[0, 0] = 1.0  # a Python scalar: a fill, no sync

    _, ops = count_ops(body)
    assert ops.total_syncs == 4, ops.table()
    assert sum(ops.views.values()) >= 1


def test_fused_helpers_equal_their_plain_forms(flat_tile, pillar_tile):
    """optical_axis is gimbal_rotation's first column, and batched GT maps equal per-scale ones, bit for bit."""
    from leap import constants as C
    from leap.learn.env.camera import gimbal_rotation, optical_axis
    from leap.learn.env.observations import gt_maps, gt_maps_scales

    g = torch.Generator().manual_seed(3)
    pan, tilt = torch.rand(5, generator=g) * 2 - 1, torch.rand(5, generator=g) - 0.5
    assert torch.equal(optical_axis(pan, tilt), gimbal_rotation(pan, tilt)[:, :, 0])
    pool = TilePool.from_tiles([flat_tile, pillar_tile], backend="numpy")
    tile = torch.tensor([0, 1, 1, 0, 1])
    xy = torch.rand(5, 2, generator=g) * torch.tensor([4.0, 3.0])
    yaw, z = torch.rand(5, generator=g) * 6 - 3, torch.rand(5, generator=g)
    goal = torch.rand(5, 2, generator=g) * 3
    both = gt_maps_scales(pool, tile, xy, yaw, z, goal, (C.FINE, C.COARSE), height_clip=2.0)
    for scale, got in zip((C.FINE, C.COARSE), both, strict=True):
        assert got.is_contiguous()
        assert torch.equal(got, gt_maps(pool, tile, xy, yaw, z, goal, scale, height_clip=2.0))


def test_cached_constants_are_plain_tensors_even_under_inference_mode():
    """A constant first made under torch.inference_mode is an ordinary tensor, usable with autograd later."""
    from leap.learn.env._device import constant

    with torch.inference_mode():
        c = constant((1.5, -2.5, 0.25), torch.device("cpu"))
    assert not c.is_inference() and c.tolist() == [1.5, -2.5, 0.25]
    x = torch.ones(3, requires_grad=True)
    (x * c).sum().backward()  # an inference tensor could not be saved for backward
    assert x.grad.tolist() == [1.5, -2.5, 0.25]


def _record() -> None:
    torch.set_num_threads(1)
    data = {case: rollout(case) for case in CASES}
    fd, tmp = tempfile.mkstemp(dir=GOLDEN.parent, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(data, f, indent=1, sort_keys=True)
        f.write("\n")
    os.replace(tmp, GOLDEN)  # atomic
    print(f"wrote {GOLDEN}: {[d['events'] for d in data.values()]}")


if __name__ == "__main__":
    if "--record" in sys.argv:
        _record()
