"""NavEnv as a whole on hand-made tiles (NumPy backend): interface, layouts, reward, variants,
in-place resets and exact resumption."""

from __future__ import annotations

import io
import math

import pytest
import torch
from envtools import make_env, set_pose

from leap import constants as C
from leap.learn.env import TilePool
from leap.learn.env.config import EnvConfig


@pytest.fixture(scope="module")
def pool(flat_tile, pillar_tile, platform_tile) -> TilePool:
    return TilePool.from_tiles([flat_tile, pillar_tile, platform_tile], backend="numpy")


def _actions(n: int, steps: int, seed: int) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return [torch.randn(n, 4, generator=g) for _ in range(steps)]


def test_interface_shapes_and_dtypes(pool):
    """reset/step return the documented keys, shapes and dtypes; info has the done-env entries."""
    env = make_env(pool, num_envs=3)
    obs = env.reset()
    assert env.action_dim == 4 and env.num_envs == 3 and env.device == torch.device("cpu")
    assert {k: tuple(v.shape[1:]) for k, v in obs.items()} == env.observation_shapes
    assert all(v.dtype == torch.float32 and v.shape[0] == 3 for v in obs.values())
    obs, rew, term, trunc, info = env.step(torch.zeros(3, 4))
    assert rew.shape == (3,) and rew.dtype == torch.float32
    assert term.dtype == torch.bool and trunc.dtype == torch.bool
    for key in ("success", "fall", "timeout", "out_of_tile", "done"):
        assert info[key].shape == (3,) and info[key].dtype == torch.bool
    assert set(info["final_obs"]) == set(obs) and info["episode_length"].tolist() == [1, 1, 1]
    with pytest.raises(ValueError, match="actions"):
        env.step(torch.zeros(3, 5))
    with pytest.raises(ValueError, match="actions"):
        env.step(torch.full((3, 4), math.nan))


def test_unobserved_cells_read_the_prior(flat_tile):
    """After reset (one image, looking forward), the cells behind the agent read (0, 1, 0, 0, 0)."""
    env = make_env([flat_tile], num_envs=2)
    obs = env.reset()
    prior = torch.tensor([0.0, 1.0, 0.0, 0.0, 0.0])[None, :, None, None]
    # Fine rows i ≤ 13 lie ≥ 0.15 m behind the body centre; the camera sees ground ≥ 0.7 m ahead.
    assert torch.equal(obs["bm_fine"][:, :, :14], prior.expand(2, 5, 14, 32))
    assert torch.equal(obs["bm_coarse"][:, :, :14], prior.expand(2, 5, 14, 32))
    assert obs["bm_fine"][:, 2].sum() > 0  # the first image did land somewhere ahead


@pytest.mark.parametrize("history_action", ["command", "raw"])
def test_robot_state_layout_by_hand(flat_tile, history_action):
    """Robot state = 4 × (a, produced v, ψ̇) newest first | cam dir | gimbal rates | z | gravity; a is
    the executed command (v, ψ̇, pan, tilt rates after the squash) or, with 'raw', the raw action."""
    env = make_env([flat_tile], num_envs=1, variant="active", history_action=history_action)

    def executed(raw):
        if history_action == "raw":
            return raw[0].tolist()
        t = torch.tanh(raw[0])
        return [-0.3 + 1.8 * (float(t[0]) + 1) / 2, 1.5 * float(t[1]), 0.9 * float(t[2]), 0.9 * float(t[3])]

    env.reset()
    set_pose(env, (1.0, 1.5), 0.0)
    env.actuation.speed_scale[:] = 0.8
    env.actuation.yaw_scale[:] = 0.5
    env.actuation.alpha[:] = 0.25
    a1 = torch.tensor([[0.0, math.atanh(0.2), math.atanh(0.5), 0.0]])  # v 0.6, ψ̇ 0.3, pan rate 0.45
    obs, *_ = env.step(a1)
    s = obs["robot"][0]
    v1, w1 = 0.25 * 0.8 * 0.6, 0.25 * 0.5 * 0.3
    torch.testing.assert_close(s[:6], torch.tensor([*executed(a1), v1, w1]))
    assert torch.equal(s[6:24], torch.zeros(18))
    pan = 0.045
    torch.testing.assert_close(s[24:27], torch.tensor([math.cos(pan), math.sin(pan), 0.0]))
    torch.testing.assert_close(s[27:29], torch.tensor([0.45, 0.0]))
    assert float(s[29]) == 0.0
    torch.testing.assert_close(s[30:33], torch.tensor([0.0, 0.0, -1.0]))
    a2 = torch.tensor([[3.0, -1.0, 0.0, -2.0]])
    obs, *_ = env.step(a2)
    s = obs["robot"][0]
    torch.testing.assert_close(s[6:12], torch.tensor([*executed(a1), v1, w1]))
    v2 = 0.25 * 0.8 * (-0.3 + 1.8 * (math.tanh(3.0) + 1) / 2) + 0.75 * v1
    torch.testing.assert_close(
        s[:6], torch.tensor([*executed(a2), v2, 0.25 * 0.5 * 1.5 * math.tanh(-1.0) + 0.75 * w1])
    )
    torch.testing.assert_close(s[28], torch.tensor(0.9 * math.tanh(-2.0)))


def test_privileged_vector_of_the_env(pillar_tile):
    """Family/instance one-hots of the tile, d_i, φ(x_t)/φ(x0*), goal in the yaw frame."""
    env = make_env([pillar_tile], num_envs=1, initial_difficulty=0.7)
    env.reset()
    set_pose(env, (1.0, 2.5), math.pi / 2)
    obs, *_ = env.step(torch.tensor([[-20.0, 0.0, 0.0, 0.0]]))  # v → −0.3·scale·α, tiny motion
    p = obs["privileged"][0]
    assert p[C.FAMILIES.index("pillars")] == 1 and p[:5].sum() == 1
    assert p[5 + 3] == 1 and p[5:105].sum() == 1
    assert float(p[105]) == pytest.approx(0.7)
    phi_star = float(env.pool.phi_spawn[0])
    assert float(p[106]) == pytest.approx(float(env.phi[0]) / phi_star)
    dx, dy = 3.5 - float(env.xy[0, 0]), 2.7 - float(env.xy[0, 1])
    torch.testing.assert_close(p[107:110], torch.tensor([dy, -dx, float(env.marker_z[0])]), atol=1e-5, rtol=0)


def test_progress_rewards_telescope(flat_tile):
    """Σ r + 0.002·T − 1[success]·… over an episode without a fall = (φ(x0) − φ(x_T))/φ(x0*)."""
    env = make_env([flat_tile], num_envs=2, seed=3)
    env.reset()
    set_pose(env, (1.5, 1.5), 0.0)
    phi0 = env.phi.clone()
    total = torch.zeros(2)
    g = torch.Generator().manual_seed(1)
    for _ in range(15):
        a = 0.5 * torch.randn(2, 4, generator=g)
        a[:, 0] = -1.0  # slow
        _obs, rew, _term, _trunc, info = env.step(a)
        assert not info["done"].any()
        total += rew + C.TIME_COST
    torch.testing.assert_close(total, (phi0 - env.phi) / env.pool.phi_spawn[env.tile], atol=1e-5, rtol=0)


def test_fall_reward_and_termination(platform_tile):
    """Walking off the platform: terminated with fall, r = −2.5 − 0.002 (no shaping), then reset."""
    env = make_env([platform_tile], num_envs=1)
    env.reset()
    set_pose(env, (2.1, 1.5), 0.0)
    for _ in range(40):
        _obs, rew, term, trunc, info = env.step(torch.tensor([[20.0, 0.0, 0.0, 0.0]]))
        if term.any():
            break
    assert bool(info["fall"][0]) and not bool(info["out_of_tile"][0]) and not bool(trunc[0])
    assert float(rew[0]) == pytest.approx(-C.FALL_PENALTY - C.TIME_COST)
    assert float(info["difficulty"][0]) == 1.0 and float(env.difficulty[0]) == pytest.approx(0.95)
    assert int(env.t[0]) == 0 and bool(env.pool.feasible_at(env.tile, env.xy)[0])


def test_success_and_timeout(flat_tile):
    """Success (+1, terminated) at the first step with φ < 0.5; a spent budget truncates (−d if struggling)."""
    env = make_env([flat_tile], num_envs=2)
    env.reset()
    set_pose(env, (2.6, 1.5), 0.0)
    env.yaw[1] = math.pi  # env 1 walks away from the goal
    env.budget[1] = 5
    phi_star = float(env.pool.phi_spawn[0])
    a = torch.tensor([[20.0, 0.0, 0.0, 0.0], [20.0, 0.0, 0.0, 0.0]])
    for k in range(1, 40):
        phi_prev = env.phi.clone()
        _obs, rew, term, trunc, info = env.step(a)
        phi_now = float(info["final_obs"]["privileged"][0, 106]) * phi_star
        if k == 5:
            assert bool(trunc[1]) and not bool(term[1]) and bool(info["timeout"][1])
            assert float(env.difficulty[1]) == pytest.approx(0.95)  # φ(x_T) > 0.5·φ(x0): struggling
        if term[0]:
            break
        assert phi_now >= 0.5
    assert bool(info["success"][0]) and phi_now < 0.5
    want = (float(phi_prev[0]) - phi_now) / phi_star + 1.0 - C.TIME_COST
    assert float(rew[0]) == pytest.approx(want, abs=1e-5)
    assert float(env.difficulty[0]) == 1.0  # +0.05, clipped at 1


def test_camera_actions_never_change_reward_or_body(pool):
    """Same seed, different camera actions: identical rewards, terminations and body paths."""
    e1, e2 = make_env(pool, num_envs=3, seed=5), make_env(pool, num_envs=3, seed=5)
    e1.reset(), e2.reset()
    g = torch.Generator().manual_seed(0)
    for a in _actions(3, 60, seed=2):
        b = a.clone()
        b[:, 2:] = 3.0 * torch.randn(3, 2, generator=g)
        _, r1, t1, u1, _ = e1.step(a)
        _, r2, t2, u2, _ = e2.step(b)
        assert torch.equal(r1, r2) and torch.equal(t1, t2) and torch.equal(u1, u2)
        assert torch.equal(e1.xy, e2.xy) and torch.equal(e1.yaw, e2.yaw)
    assert not torch.equal(e1.pan, e2.pan)


def test_passive_never_moves_the_gaze(pool):
    """Passive: pan = tilt = 0 and zero gimbal rates whatever the camera action."""
    env = make_env(pool, num_envs=3, variant="passive")
    env.reset()
    for a in _actions(3, 30, seed=4):
        obs, *_ = env.step(3 * a)
        assert env.pan.abs().max() == 0 and env.tilt.abs().max() == 0
        assert torch.equal(obs["robot"][:, 24:29], torch.tensor([1.0, 0.0, 0.0, 0.0, 0.0]).expand(3, 5))


def test_sweep_follows_the_formula_within_the_rate_limit(pool):
    """Sweep: (pan, tilt) = the §11 formula at t = k·dt with the episode's phases; |rate| ≤ 0.9."""
    env = make_env(pool, num_envs=3, variant="sweep")
    env.reset()
    for a in _actions(3, 80, seed=6):
        env.step(a)
        t = env.t.float() * 0.1
        ph = env.sweep.phase
        pan = math.radians(85) * torch.sin(2 * math.pi * t / 12 + ph[:, 0])
        tilt = math.radians(-30) + math.radians(30) * torch.sin(2 * math.pi * t / 7.4 + ph[:, 1])
        torch.testing.assert_close(env.pan, pan.clamp(-C.PAN_LIMIT, C.PAN_LIMIT), atol=1e-5, rtol=0)
        torch.testing.assert_close(env.tilt, tilt, atol=1e-5, rtol=0)
        assert env.gimbal_rates.abs().max() <= C.GIMBAL_RATE_MAX + 1e-6


def test_resets_in_place_only_touch_finished_envs(platform_tile):
    """Env 0 falls; env 1 keeps its state and its observation equals its pre-reset one."""
    env = make_env([platform_tile], num_envs=2)
    env.reset()
    set_pose(env, (2.25, 1.5), 0.0)
    env.yaw[1] = math.pi  # env 1 walks away from the edge, towards the goal side
    env.xy[1] = torch.tensor([1.9, 1.5])
    env.phi = env.pool.phi_at(env.tile, env.xy)
    env.phi0 = env.phi.clone()
    a = torch.tensor([[20.0, 0.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0]])
    for _ in range(10):
        before = {k: getattr(env, k)[1].clone() for k in ("t", "marker_z", "budget", "phi0")}
        d_before = env.difficulty.clone()
        obs, _rew, _term, _trunc, info = env.step(a)
        if info["done"][0]:
            break
    assert bool(info["done"][0]) and not bool(info["done"][1])
    for k, v in obs.items():
        assert torch.equal(v[1], info["final_obs"][k][1]), k
        assert not torch.equal(v[0], info["final_obs"][k][0]) or k.startswith("gt_"), k
    assert int(env.t[1]) == int(before["t"]) + 1 and int(env.t[0]) == 0
    assert torch.equal(env.marker_z[1], before["marker_z"]) and torch.equal(env.budget[1], before["budget"])
    assert env.difficulty[1] == d_before[1] and env.difficulty[0] == pytest.approx(d_before[0] - 0.05)


def test_state_dict_round_trip_reproduces_the_next_steps(pool):
    """Save mid-run (through torch.save), keep stepping, load into a fresh env: identical steps."""
    env = make_env(pool, num_envs=3, seed=9, variant="sweep")
    env.reset()
    acts = _actions(3, 50, seed=7)
    for a in acts[:20]:
        env.step(a)
    buf = io.BytesIO()
    torch.save(env.state_dict(), buf)
    first = [env.step(a) for a in acts[20:]]
    other = make_env(pool, num_envs=3, seed=123, variant="sweep")
    buf.seek(0)
    other.load_state_dict(torch.load(buf, weights_only=False))
    for (o1, r1, t1, u1, _i1), a in zip(first, acts[20:], strict=True):
        o2, r2, t2, u2, _i2 = other.step(a)
        assert torch.equal(r1, r2) and torch.equal(t1, t2) and torch.equal(u1, u2)
        for k in o1:
            assert torch.equal(o1[k], o2[k]), k
    assert any(bool(i["done"].any()) for *_, i in first)  # the window crossed at least one reset


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_env_matches_cpu(flat_tile, pillar_tile):
    """On cuda (NumPy backend via the host) outputs stay on the device and, from the same episode
    state, the body path, rewards and terminations match the cpu run until the first reset."""
    tiles = [flat_tile, pillar_tile]
    cpu, gpu = make_env(tiles, num_envs=4, seed=1), make_env(tiles, num_envs=4, seed=1, device="cuda")
    cpu.reset()
    gpu.reset()
    # Same episodes on both (the generators are device-specific: keep the gpu's own streams).
    gpu.load_state_dict(
        {**cpu.state_dict(), "rng": gpu._rng.get_state(), "noise_rng": gpu._noise_rng.get_state()}
    )
    for a in _actions(4, 30, seed=3):
        o1, r1, t1, u1, _ = cpu.step(a)
        o2, r2, t2, u2, _ = gpu.step(a.cuda())
        assert all(v.device.type == "cuda" for v in o2.values()) and r2.device.type == "cuda"
        assert {k: v.shape for k, v in o1.items()} == {k: v.shape for k, v in o2.items()}
        assert torch.equal(t1, t2.cpu()) and torch.equal(u1, u2.cpu())
        torch.testing.assert_close(r1, r2.cpu(), atol=1e-4, rtol=0)
        torch.testing.assert_close(cpu.xy, gpu.xy.cpu(), atol=1e-4, rtol=0)
        torch.testing.assert_close(o1["robot"], o2["robot"].cpu(), atol=1e-4, rtol=0)
        if t1.any() or u1.any():
            break


def test_stall_truncation_ends_a_standing_episode_as_a_struggling_timeout(flat_tile):
    """With stall_timeout_s, an agent that makes no progress ends after that time as a timeout (a
    truncation) flagged ``stalled``, and the curriculum counts it as a struggle; without it, no stall."""
    stand = torch.tensor([[math.atanh(-2.0 / 3.0), 0.0, 0.0, 0.0]])  # squashed speed 0 m/s
    for stall_s, want in ((1.0, 10), (None, None)):
        env = make_env([flat_tile], num_envs=1, stall_timeout_s=stall_s, initial_difficulty=0.5)
        env.reset()
        d0 = float(env.difficulty[0])
        ended_at = None
        for t in range(1, 40):
            _, _, terminated, truncated, info = env.step(stand)
            if bool(info["done"][0]):
                ended_at = t
                assert bool(truncated[0]) and not bool(terminated[0]) and bool(info["stalled"][0])
                break
        assert ended_at == want
        if want is not None:
            assert float(env.difficulty[0]) < d0
    with pytest.raises(ValueError, match="stall_timeout_s"):
        EnvConfig(stall_timeout_s=0.0)
