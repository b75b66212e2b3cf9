"""The graphed step core (``NavEnv(..., cuda_graphs=True)``, :mod:`leap.learn.env.graph`).

On a CPU the runner's emulation mode runs the whole protocol (warm-up, state discovery, copy-in,
copy-back, noise into the static buffer, output clones) with the core called eagerly in place of
capture and replay: it must give the plain eager step bit for bit, and no tensor the step rebinds may
escape the discovered state. The CUDA test compares a captured graph with the eager step on a card.
"""

from __future__ import annotations

import pytest
import torch

from leap.learn.env import NavEnv, TilePool, cpu_test_config
from leap.learn.env import graph as G
from leap.learn.env.env import BodyAdvance

N = 8


def _have_warp() -> bool:
    try:
        import leap

        leap.get_backend("warp")
    except Exception:
        return False
    return True


needs_warp = pytest.mark.skipif(not _have_warp(), reason="needs the warp backend")

CONFIGS = {
    "active": dict(variant="active"),
    "sweep-stall": dict(variant="sweep", stall_timeout_s=1.0),
    "passive-raw": dict(variant="passive", history_action="raw"),
}


def _env(tiles, device: str = "cpu", *, cuda_graphs: bool = False, **cfg) -> NavEnv:
    pool = TilePool.from_tiles(tiles, backend="warp", device=device)
    config = cpu_test_config(num_envs=N, initial_difficulty=0.5, **cfg)
    return NavEnv(config, pool, device=device, seed=5, cuda_graphs=cuda_graphs)


def _emulated(tiles, **cfg) -> NavEnv:
    env = _env(tiles, **cfg)
    env._graph = G.StepGraph(env, emulate=True)
    return env


def _actions(steps: int, device: str = "cpu", seed: int = 11) -> list[torch.Tensor]:
    """Forward-biased random actions: successes, falls and (with short budgets) timeouts."""
    g = torch.Generator().manual_seed(seed)
    out = []
    for _ in range(steps):
        a = 2.0 * torch.randn(N, 4, generator=g)
        a[:, 0] = a[:, 0].abs() + 1.0
        out.append(a.to(device))
    return out


def _short_budgets(env: NavEnv) -> None:
    env.budget[:4] = torch.tensor([3, 5, 8, 13], device=env.device)


def _assert_same_step(got, want, where: str, *, belief_tol: float = 0.0) -> None:
    """Two step results equal bit for bit (NaN = NaN), with the same aliasing: ``final_obs`` is the
    returned obs dict exactly when no episode ended, the truncation flags are ``info["timeout"]``.
    ``belief_tol``: tolerance of the belief views' μ̂ and σ̂ channels (0 = exact)."""
    (o1, r1, t1, u1, i1), (o2, r2, t2, u2, i2) = got, want
    assert (i1["final_obs"] is o1) == (i2["final_obs"] is o2), where
    assert u1 is i1["timeout"] and u2 is i2["timeout"], where
    assert i1.keys() == i2.keys() and o1.keys() == o2.keys(), where

    def same(a, b, name):
        if name.split("/")[-1].startswith("bm_") and belief_tol:
            torch.testing.assert_close(a[:, :2], b[:, :2], rtol=belief_tol, atol=belief_tol, equal_nan=True)
            a, b = a[:, 2:], b[:, 2:]
        torch.testing.assert_close(a, b, rtol=0, atol=0, equal_nan=True, msg=lambda m: f"{where} {name}: {m}")

    for k in o2:
        same(o1[k], o2[k], f"obs/{k}")
    same(r1, r2, "reward")
    same(t1, t2, "terminated")
    same(u1, u2, "truncated")
    for k in i2:
        if k == "final_obs":
            for kk in i2[k]:
                same(i1[k][kk], i2[k][kk], f"final_obs/{kk}")
        else:
            same(i1[k], i2[k], f"info/{k}")


def _reachable(obj, prefix=(), depth=4, seen=None) -> dict[tuple, torch.Tensor]:
    """Every tensor reachable from ``obj`` through attributes of ``leap`` objects, dicts, lists and
    tuples, ``depth`` levels deep (deeper than the runner's discovery), by path; not the runner."""
    seen = set() if seen is None else seen
    found: dict[tuple, torch.Tensor] = {}
    if depth < 0 or id(obj) in seen:
        return found
    seen.add(id(obj))
    if isinstance(obj, dict):
        items = list(obj.items())
    elif isinstance(obj, list | tuple):
        items = list(enumerate(obj))
    elif type(obj).__module__.startswith("leap.") and hasattr(obj, "__dict__"):
        items = [(k, v) for k, v in vars(obj).items() if not isinstance(v, G.StepGraph)]
    else:
        return found
    for k, v in items:
        if isinstance(v, torch.Tensor):
            found[(*prefix, k)] = v
        else:
            found.update(_reachable(v, (*prefix, k), depth - 1, seen))
    return found


def _rebound(before: dict, after: dict) -> set:
    return {p for p in before.keys() | after.keys() if before.get(p) is not after.get(p)}


# -- CPU: the emulated protocol ---------------------------------------------------------------------
@needs_warp
@pytest.mark.parametrize("name", list(CONFIGS))
def test_emulated_graph_steps_equal_eager_steps(name, flat_tile, pillar_tile, platform_tile):
    """45 emulated steps (3 warm-up, then the buffered protocol) equal the plain eager step bit for
    bit, across many in-place resets of every kind; the noise stream stays the eager one."""
    tiles = [flat_tile, pillar_tile, platform_tile]
    eager, emu = _env(tiles, **CONFIGS[name]), _emulated(tiles, **CONFIGS[name])
    first, emu_first = eager.reset(), emu.reset()
    assert all(torch.equal(first[k], emu_first[k]) for k in first)
    events = dict(success=0, fall=0, timeout=0)
    for i, a in enumerate(_actions(45)):
        if i == 0:
            _short_budgets(eager)
            _short_budgets(emu)
        want, got = eager.step(a), emu.step(a)
        _assert_same_step(got, want, f"step {i}")
        for k in events:
            events[k] += int(want[4][k].sum())
        assert emu._graph.captured == (i >= G.GRAPH_WARMUP)
    assert all(v >= 2 for v in events.values()), events
    assert emu._graph.captures == 1
    assert torch.equal(eager._noise_rng.get_state(), emu._noise_rng.get_state())
    assert torch.equal(eager._rng.get_state(), emu._rng.get_state())


@needs_warp
def test_emulated_protocol_keeps_every_state_tensor_in_its_buffer(flat_tile, pillar_tile, platform_tile):
    """Whatever the step rebinds — the core, its copy-back, the eager resets — is discovered state:
    every tensor rebound anywhere below the env (searched deeper than the discovery) has a buffer.
    Before and after every emulated core each state attribute is its buffer; the buffers keep their
    identity from step to step, so the graph reads and writes the same memory."""
    env = _emulated([flat_tile, pillar_tile, platform_tile], **CONFIGS["sweep-stall"])
    runner = env._graph
    env.reset()
    _short_budgets(env)
    core, run_core = env._step_core, runner._run_core
    rebound_by_core: set = set()
    bound_after: list[bool] = []

    def spy_core(actions, noise):
        assert actions is runner._actions and noise is runner._noise  # the static inputs
        assert all(G._get(env, p) is b for p, b in runner.buffers.items())  # what a graph reads
        before = _reachable(env)
        out = core(actions, noise)
        rebound_by_core.update(_rebound(before, _reachable(env)))
        return out

    def spy_run_core():
        out = run_core()
        bound_after.append(all(G._get(env, p) is b for p, b in runner.buffers.items()))
        return out

    buffers = None
    for i, a in enumerate(_actions(40)):
        if i == G.GRAPH_WARMUP:  # the capture step: spy from here on
            env._step_core, runner._run_core = spy_core, spy_run_core
        before = _reachable(env)
        env.step(a)
        if runner.captured:
            if buffers is None:
                buffers = dict(runner.buffers)
            assert runner.buffers.keys() == buffers.keys()
            assert all(runner.buffers[p] is b for p, b in buffers.items())
            missed = _rebound(before, _reachable(env)) - buffers.keys()
            assert not missed, f"step {i} rebinds tensors the graph does not know: {sorted(missed)}"
    env._step_core = core
    assert bound_after and all(bound_after) and len(bound_after) == 40 - G.GRAPH_WARMUP
    assert rebound_by_core and rebound_by_core <= buffers.keys()
    # The discovery holds the episode state, the actuation, sweep and curriculum and both belief grids.
    for path in [("xy",), ("history",), ("actuation", "u"), ("sweep", "phase"), ("curriculum", "difficulty")]:
        assert path in buffers, path
    assert ("beliefs", "fine", "stats") in buffers and ("beliefs", "coarse", "origin") in buffers


@needs_warp
def test_emulated_graph_follows_load_state_dict(flat_tile, pillar_tile, platform_tile):
    """After the graph is captured, loading another env's state (new tensors everywhere) is copied
    into the buffers: the next steps equal that env's own."""
    tiles = [flat_tile, pillar_tile, platform_tile]
    eager, emu = _env(tiles, **CONFIGS["active"]), _emulated(tiles, **CONFIGS["active"])
    eager.reset()
    emu.reset()
    acts = _actions(50, seed=3)
    for a in acts[:10]:
        emu.step(a)
    for a in acts[:25]:
        eager.step(a)  # eager runs ahead: another state
    assert emu._graph.captured
    emu.load_state_dict(eager.state_dict())
    for i, a in enumerate(acts[25:]):
        _assert_same_step(emu.step(a), eager.step(a), f"step {i} after the load")
    assert emu._graph.captures == 1  # same layout: the graph stays


@needs_warp
def test_a_changed_state_layout_captures_anew(flat_tile, pillar_tile, platform_tile):
    """A tensor attribute that appears (here a tile assignment) drops the graph: the runner warms up
    and captures again, and the steps still equal the eager ones."""
    tiles = [flat_tile, pillar_tile, platform_tile]
    eager, emu = _env(tiles), _emulated(tiles)
    eager.reset()
    emu.reset()
    for i, a in enumerate(_actions(30, seed=4)):
        if i == 8:
            for env in (eager, emu):
                env.tile_assignment = torch.arange(N) % env.pool.num_tiles
        _assert_same_step(emu.step(a), eager.step(a), f"step {i}")
        if i == 8:
            assert not emu._graph.captured
    assert emu._graph.captured and emu._graph.captures == 2
    assert ("tile_assignment",) in emu._graph.buffers


@needs_warp
def test_a_core_that_adds_state_is_refused(flat_tile, pillar_tile):
    """A core that leaves a new tensor attribute behind (state the graph would not copy) fails loudly."""
    env = _emulated([flat_tile, pillar_tile])
    env.reset()
    core = env._step_core

    def leaky(actions, noise):
        out = core(actions, noise)
        env.scratch = torch.zeros(3)
        return out

    for a in _actions(G.GRAPH_WARMUP, seed=5):
        env.step(a)
    env._step_core = leaky
    with pytest.raises(RuntimeError, match=r"after NavEnv._step_core: added tensor state \['env.scratch'\]"):
        env.step(_actions(1, seed=6)[0])


@needs_warp
def test_a_core_that_changes_a_state_layout_is_refused(flat_tile, pillar_tile):
    """A core that leaves a state tensor in another shape (one its buffer cannot take) fails loudly,
    naming the attribute."""
    env = _emulated([flat_tile, pillar_tile])
    env.reset()
    core = env._step_core

    def reshaping(actions, noise):
        out = core(actions, noise)
        env.actuation.u = env.actuation.u[:, :1].clone()
        return out

    for a in _actions(G.GRAPH_WARMUP, seed=5):
        env.step(a)
    env._step_core = reshaping
    with pytest.raises(
        RuntimeError, match=r"changed env.actuation.u from torch.float32 \(8, 2\) to torch.float32 \(8, 1\)"
    ):
        env.step(_actions(1, seed=6)[0])


def test_static_noise_draw_equals_the_eager_draw():
    """``randn(..., generator=g, out=buffer)`` gives the numbers (and the generator state) of the
    render's own draw."""
    for shape in ((8, 960), (3, 7)):
        g1, g2 = torch.Generator().manual_seed(9), torch.Generator().manual_seed(9)
        want = torch.randn(shape, generator=g1, dtype=torch.float32)
        buf = torch.empty(shape)
        torch.randn(shape, generator=g2, out=buf)
        assert torch.equal(buf, want) and torch.equal(g1.get_state(), g2.get_state())


def test_cuda_graphs_refuses_what_it_cannot_graph(flat_tile, pillar_tile, monkeypatch):
    """cuda_graphs=True names itself in the error: a NumPy backend, a backend a graph cannot capture,
    a replaced body, a CPU device."""
    tiles = [flat_tile, pillar_tile]
    numpy_pool = TilePool.from_tiles(tiles, backend="numpy")
    with pytest.raises(ValueError, match=r"cuda_graphs needs a backend that takes torch tensors; 'numpy'"):
        NavEnv(cpu_test_config(), numpy_pool, cuda_graphs=True)
    if not _have_warp():
        return
    pool = TilePool.from_tiles(tiles, backend="warp")

    class OwnBody(NavEnv):
        def _advance_body(self, u: torch.Tensor) -> BodyAdvance:
            return super()._advance_body(u)

    with pytest.raises(ValueError, match=r"cuda_graphs .* OwnBody replaces _advance_body"):
        OwnBody(cpu_test_config(), pool, cuda_graphs=True)
    with pytest.raises(ValueError, match=r"cuda_graphs needs a CUDA device, got cpu"):
        NavEnv(cpu_test_config(), pool, cuda_graphs=True)
    with monkeypatch.context() as m:
        m.setattr(type(pool.backend), "cuda_graph_capturable", False)
        with pytest.raises(
            ValueError, match=r"cuda_graphs needs a backend whose kernels .* 'warp' is not one"
        ):
            NavEnv(cpu_test_config(), pool, cuda_graphs=True)
    with pytest.raises(ValueError, match="OwnBody replaces _advance_body"):
        G.StepGraph(OwnBody(cpu_test_config(), pool), emulate=True)


# -- CUDA: a captured graph ---------------------------------------------------------------------------
@pytest.mark.cuda
@needs_warp
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("name", ["active", "sweep-stall"])
def test_cuda_graphed_step_matches_the_eager_step(name, flat_tile, pillar_tile, platform_tile):
    """Warp on CUDA, one seed: 40 graphed steps equal 40 eager ones, resets included, then again after
    loading an eager env's state into the graphed one.

    Bit-identical except the belief views' μ̂ and σ̂ channels: the belief update adds terrain points
    into the grid sums with float atomics, whose order — and so the last bits of S1 and S2 — is not
    fixed on a GPU, not even between two eager runs. Those channels are compared within 1e-4
    (absolute and relative: float32 sums of at most a few hundred terms per cell, decayed over the
    steps, differ by ~1e-5 relative from reordering; a protocol error — stale or missing state, a
    wrong pose — moves the views by whole cells); the count channels (atomic adds of 1.0 in any order give the same sum), the poses, rewards,
    terminations, GT maps and every info entry must match exactly. Returned tensors are fresh: a
    step's outputs keep their values through the next replay."""
    tiles = [flat_tile, pillar_tile, platform_tile]
    eager = _env(tiles, "cuda", **CONFIGS[name])
    graphed = _env(tiles, "cuda", cuda_graphs=True, **CONFIGS[name])
    eager.reset()
    graphed.reset()
    _short_budgets(eager)
    _short_budgets(graphed)
    acts = _actions(80, "cuda")
    resets = 0
    previous = None
    for i, a in enumerate(acts[:40]):
        want, got = eager.step(a), graphed.step(a)
        _assert_same_step(got, want, f"step {i}", belief_tol=1e-4)
        resets += int(want[4]["done"].sum())
        if previous is not None:  # the last step's outputs survived this replay
            held, copy = previous
            for k in copy:
                assert torch.equal(held[k], copy[k]), k
        previous = (got[0], {k: v.clone() for k, v in got[0].items()})
    torch.cuda.synchronize()
    assert resets >= 4 and graphed._graph.captured and graphed._graph.captures == 1
    # Load the eager env's state (after ten more eager steps) into the graphed one.
    for a in acts[40:50]:
        eager.step(a)
    graphed.load_state_dict(eager.state_dict())
    for i, a in enumerate(acts[50:]):
        _assert_same_step(graphed.step(a), eager.step(a), f"step {i} after the load", belief_tol=1e-4)
    assert graphed._graph.captures == 1
    assert torch.equal(eager._noise_rng.get_state(), graphed._noise_rng.get_state())
