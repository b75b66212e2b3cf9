"""``EnvConfig.tile_sampling``: each environment's tiles, uniformly from the pool or within its family."""

from __future__ import annotations

import pytest
import torch
from envtools import flat_heights, make_env, solved_tile

from leap.constants import FAMILIES
from leap.learn.env import TilePool, cpu_test_config


@pytest.fixture(scope="module")
def mixed_pool() -> TilePool:
    """Seven flat tiles of three families, unequal in number: islands ×3, pillars ×1, decoys ×3, in
    an interleaved pool order."""
    fams = ["decoys", "islands", "pillars", "islands", "decoys", "islands", "decoys"]
    tiles = [
        solved_tile(flat_heights(), goal_xy=(3.5, 1.5), chain=[(0.5, 1.5), (3.5, 1.5)], family=f, seed=k)
        for k, f in enumerate(fams)
    ]
    return TilePool.from_tiles(tiles, backend="numpy")


def _tiles_over_resets(env, resets: int) -> torch.Tensor:
    """The tile of every environment after each of ``resets`` full resets, shape (resets, N)."""
    seen = []
    for _ in range(resets):
        env.reset()
        seen.append(env.tile.clone())
    return torch.stack(seen)


def test_family_sampling_keeps_each_environment_in_its_family(mixed_pool):
    env = make_env(mixed_pool, num_envs=8, tile_sampling="family")
    seen = _tiles_over_resets(env, 40)
    family = mixed_pool.family[seen]  # (resets, N)
    assert (family == family[:1]).all(), "an environment changed family between episodes"
    # Environment i keeps family slot i mod 3, the families in index order.
    order = sorted({FAMILIES.index(f) for f in ("decoys", "islands", "pillars")})
    want = torch.tensor([order[i % 3] for i in range(8)])
    assert torch.equal(family[0], want)
    # Within a family every layout comes up (40 draws of 3 tiles: all appear for this seed, and a
    # missing one has probability < 3·(2/3)^40 ≈ 3e-7), and only that family's tiles do.
    for i in range(8):
        members = set(torch.nonzero(mixed_pool.family == want[i])[:, 0].tolist())
        assert set(seen[:, i].tolist()) == members


def test_pool_sampling_mixes_the_families(mixed_pool):
    env = make_env(mixed_pool, num_envs=8)
    assert env.cfg.tile_sampling == "pool"
    family = mixed_pool.family[_tiles_over_resets(env, 40)]
    changed = (family != family[:1]).any(dim=0)
    assert changed.all(), "uniform pool sampling should move every environment across families"


def test_family_sampling_reaches_the_curriculum_per_family(mixed_pool):
    """The mid-episode resets (``step``) draw within the family too, not only ``reset``."""
    env = make_env(mixed_pool, num_envs=6, tile_sampling="family", initial_difficulty=0.0)
    env.reset()
    fam0 = mixed_pool.family[env.tile].clone()
    ended = 0
    for _ in range(30):
        info = env.step(torch.zeros(6, 4))[4]
        ended += int(info["done"].sum())
        assert torch.equal(mixed_pool.family[env.tile], fam0)
    assert ended > 0, "d = 0 spawns at the goal: episodes must end and restart within the test"


def test_pinned_tiles_override_family_sampling(mixed_pool):
    from leap.learn.env import NavEnv

    pinned = torch.tensor([2, 2, 0, 1])
    env = NavEnv(cpu_test_config(tile_sampling="family"), mixed_pool, tile_assignment=pinned)
    env.reset()
    assert torch.equal(env.tile, pinned)


def test_pinned_episodes_do_not_depend_on_tile_sampling(mixed_pool):
    """With pinned tiles (evaluation, validation) the spawns, headings and noise are the same for a
    policy trained with either sampling, so two such runs play the same episodes."""
    from leap.learn.env import NavEnv

    pinned = torch.tensor([2, 2, 0, 1, 6, 5])
    envs = [
        NavEnv(
            cpu_test_config(num_envs=6, tile_sampling=s, initial_difficulty=0.3),
            mixed_pool,
            tile_assignment=pinned,
            seed=3,
        )
        for s in ("pool", "family")
    ]
    obs = [e.reset() for e in envs]
    for k in obs[0]:
        assert torch.equal(obs[0][k], obs[1][k]), k
    for _ in range(5):
        steps = [e.step(torch.full((6, 4), 0.3)) for e in envs]
        for k in steps[0][0]:
            assert torch.equal(steps[0][0][k], steps[1][0][k]), k
    assert torch.equal(envs[0].yaw, envs[1].yaw) and torch.equal(envs[0].xy, envs[1].xy)


def test_family_sampling_needs_an_environment_per_family(mixed_pool):
    with pytest.raises(ValueError, match="num_envs must be ≥ the pool's 3 terrain families"):
        make_env(mixed_pool, num_envs=2, tile_sampling="family")


def test_training_config_needs_an_environment_per_family():
    """leap-train refuses the combination before it solves any tile."""
    from leap.learn.config import paper

    with pytest.raises(ValueError, match=r"num_envs \(3\) must be ≥ the 5 families"):
        paper(num_envs=3)
    assert paper(num_envs=3, families=("islands", "crests")).num_envs == 3
    from dataclasses import replace

    pool_env = replace(paper().env, tile_sampling="pool")
    assert paper(num_envs=3, env=pool_env).num_envs == 3


def test_tile_sampling_is_checked():
    with pytest.raises(ValueError, match="tile_sampling must be one of"):
        cpu_test_config(tile_sampling="families")
