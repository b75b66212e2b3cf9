"""Fixed-difficulty validation during training (docs/training.md, "Validation").

The curriculum's success rate is ≈ 0.5 by construction (it moves d until the policy succeeds about
as often as it struggles), so it says little about competence. Every ``validate_every`` iterations
``leap-train`` therefore runs a small evaluation at FIXED spawn distances on VALIDATION layouts:
tile seeds ``VALIDATION_SEED_OFFSET + k``, disjoint from the training seeds (0–99) and from the
held-out layouts of ``leap-eval`` (``HELDOUT_SEED_OFFSET + k``), so recipes can be chosen on them
without touching the held-out protocol that reports results.

One validation = one episode per row, rows = action modes × difficulties × episodes; row e plays
validation tile e mod T. The environment is rebuilt with the same seed every time, so each
validation replays the same spawns, headings and actuation draws: successive points differ only by
the policy. The mean-action rows run the deployed behaviour (``leap-eval``'s default); the sampled
rows the stochastic policy PPO trains (the same noise stream every time). The stall truncation of
training (``EnvConfig.stall_timeout_s``) is off here, and the curriculum is frozen.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import replace

import torch
from torch import Tensor

from leap.constants import FAMILIES
from leap.learn.curves import VALIDATION_EPISODES, validation_family_key, validation_key

VALIDATION_SEED_OFFSET = 2_000_000
"""Validation layouts use tile seeds VALIDATION_SEED_OFFSET + k (disjoint from training and held-out seeds)."""
CHECK_EVERY = 16
"""Control steps between the host's reads of whether any validation episode still runs."""


def validation_seeds(count: int) -> list[int]:
    """The first ``count`` validation tile seeds."""
    if int(count) < 1:
        raise ValueError(f"count must be ≥ 1, got {count}")
    return [VALIDATION_SEED_OFFSET + k for k in range(int(count))]


class Validator:
    """Runs the fixed-difficulty validation of one training run.

    Args:
        cfg: The training config (``TrainConfig``): its environment, families, tile resolution,
            backend, ``cuda_graphs`` (the validation environment's step is graphed like the
            training's: its episodes run ≈ 1 500 steps of a few hundred envs, launch-bound) and
            ``validation_*`` fields.
        device: Torch device of the training.
        tiles: Solved validation tiles (default: loaded or solved through the tile cache).
        seed: Seed of the validation episodes' randomisation (fixed for a run).
    """

    def __init__(self, cfg, device: torch.device | str, *, tiles=None, seed: int = 0) -> None:
        from leap.learn.env import TilePool

        self.cfg = cfg
        self.device = torch.device(device)
        if tiles is None:
            from leap.terrain.cache import load_or_solve_many

            requests = [(f, s) for f in cfg.families for s in validation_seeds(cfg.validation_layouts)]
            tiles = load_or_solve_many(
                requests, resolution=cfg.tile_resolution, backend=cfg.backend, device=str(self.device)
            )
        self.pool = TilePool.from_tiles(tiles, backend=cfg.backend, device=self.device)
        self.difficulties = tuple(float(d) for d in cfg.validation_difficulties)
        self.modes = ("mean", "sampled") if cfg.validation_sampled else ("mean",)
        n_ep = int(cfg.validation_episodes)
        rows = [(m, d, e) for m in self.modes for d in self.difficulties for e in range(n_ep)]
        self.num_rows = len(rows)
        dev = self.device
        self.row_difficulty = torch.tensor([d for _, d, _ in rows], dtype=torch.float32, device=dev)
        self.row_sampled = torch.tensor([m == "sampled" for m, _, _ in rows], device=dev)
        self.row_tile = torch.tensor([e % self.pool.num_tiles for _, _, e in rows], device=dev)
        self.row_family = self.pool.family[self.row_tile]
        self.families = sorted(set(self.row_family[:n_ep].tolist()))  # those the episodes of one d play
        self.env_cfg = replace(
            cfg.env_config(), num_envs=self.num_rows, curriculum_step=0.0, stall_timeout_s=None
        )
        self.seed = int(seed)
        self.episodes = n_ep

    @torch.no_grad()
    def run(
        self,
        policy,
        forward: Callable[[dict[str, Tensor]], tuple[Tensor, Tensor]] | None = None,
        autocast: Callable[[], contextlib.AbstractContextManager] | None = None,
    ) -> dict[str, float]:
        """One validation of ``policy`` (an ``ActorCritic``); returns the log scalars.

        Args:
            policy: The actor-critic (its ``sample`` and action mask are used).
            forward: The batched forward to use (e.g. the compiled one); default ``policy``.
            autocast: Context factory for the forward pass (training's bf16 autocast), or None.

        Returns:
            ``val/d{d}/success``, ``/fall``, ``/timeout`` per spawn distance (mean action), the same
            with suffix ``_sampled`` for the sampled policy, ``val/d{d}/family/<family>`` (each
            family's success, mean action), ``val/episodes`` (per d and mode),
            ``val/steps`` (control steps run) and ``val/seconds``.
        """
        from leap.learn.env import NavEnv

        t0 = time.perf_counter()
        forward = policy if forward is None else forward  # a compiled module has no truth value
        autocast = autocast or contextlib.nullcontext
        was_training = policy.training
        policy.eval()
        env = NavEnv(
            self.env_cfg,
            self.pool,
            device=str(self.device),
            seed=self.seed,
            tile_assignment=self.row_tile,
            cuda_graphs=self.cfg.cuda_graphs,  # graphed like the training's step
        )
        env.curriculum.load_state_dict({"difficulty": self.row_difficulty.cpu(), "step": 0.0})
        obs = env.reset()
        gen = torch.Generator(device=self.device).manual_seed(self.seed + 1)
        n = self.num_rows
        running = torch.ones(n, dtype=torch.bool, device=self.device)
        outcome = torch.zeros(3, n, dtype=torch.bool, device=self.device)  # success, fall, timeout
        max_steps = int(env.budget.max()) + 1  # every first episode has ended by then
        steps = 0
        while steps < max_steps:
            with autocast():
                mean, _ = forward(obs)
            mean = mean.float()
            actions = torch.where(self.row_sampled[:, None], policy.sample(mean, gen), mean)
            obs, _, _, _, info = env.step(actions)
            done = info["done"] & running
            outcome |= done[None] & torch.stack((info["success"], info["fall"], info["timeout"]))
            running &= ~done
            steps += 1
            if steps % CHECK_EVERY == 0 and not bool(running.any()):
                break
        policy.train(was_training)
        rates = outcome.float()
        out: dict[str, float] = {}
        for mode in self.modes:
            suffix = "" if mode == "mean" else "_sampled"
            for d in self.difficulties:
                rows = (self.row_difficulty == d) & (self.row_sampled == (mode == "sampled"))
                r = rates[:, rows].mean(dim=1).tolist()
                for name, v in zip(("success", "fall", "timeout"), r, strict=True):
                    out[validation_key(d, name + suffix)] = v
                if mode == "mean":  # each family's success: which terrains the mean hides
                    for f in self.families:
                        sel = rows & (self.row_family == f)
                        out[validation_family_key(d, FAMILIES[f])] = float(rates[0, sel].mean())
        out[VALIDATION_EPISODES] = float(self.episodes)
        out["val/steps"] = float(steps)
        out["val/seconds"] = time.perf_counter() - t0
        return out
