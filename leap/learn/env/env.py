"""``NavEnv``: N navigation environments stepped in lockstep as torch tensors (§5–§9, §11).

The class only composes the parts — the tile pool (``tiles``), the curriculum (``curriculum``),
the actuation and body dynamics (``dynamics``), the gimbal and camera (``camera``, ``gaze``), the
backend's belief maps (§8), the observation terms (``observations``) and the reward
(``reward``) — and keeps the per-environment episode state.

One control step (dt = 0.1 s), for every environment at once:

1. squash the raw action; scale and smooth the body channels (EMA); gimbal rates from the
   action (active/gt), the sweep script (sweep) or zero (passive); integrate and clip the gimbal;
2. advance the body (:meth:`NavEnv._advance_body`: the §6 kinematic body — blocked and fall
   rules, foot height z_t, attitude from the footprint; a subclass may replace it, e.g. the
   full-body Go2 of ``leap.go2.fullbody``);
3. φ(x_t), reward, success / fall / timeout;
4. render the depth image at the new pose, update both belief maps, build the observation;
5. finished environments: update the curriculum, start a new episode in place (new tile, spawn,
   randomisation, empty belief integrated with a first image at the spawn), and overwrite their
   rows of the observation. ``info["final_obs"]`` keeps the rows from step 4.

Steps 1–4 are the step's core (:meth:`NavEnv._step_core`: static shapes, no host sync), which
``cuda_graphs=True`` replays as one CUDA graph (:mod:`leap.learn.env.graph`); step 5 reads the done
indices (the step's one host sync) and stays eager.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from leap import constants as C
from leap._arrays import check_array, finite_checks
from leap.api import Backend, BeliefState, get_backend
from leap.learn.env import observations as obs_terms
from leap.learn.env.camera import CameraRig, camera_pose, integrate_gimbal, optical_axis
from leap.learn.env.config import EnvConfig, Variant
from leap.learn.env.curriculum import Curriculum, struggling, time_budget_steps
from leap.learn.env.dynamics import Actuation, body_attitude, integrate_body, squash_actions
from leap.learn.env.gaze import SweepGaze
from leap.learn.env.graph import StepGraph
from leap.learn.env.reward import reward as step_reward
from leap.learn.env.reward import success as is_success
from leap.learn.env.tiles import TilePool
from leap.learn.policy import ACTION_DIM

__all__ = ["BodyAdvance", "NavEnv"]


@dataclass(eq=False)
class BodyAdvance:
    """The body after one control step, as :meth:`NavEnv._advance_body` returns it (shapes (N,)
    unless noted; everything the rest of the step reads from the body).

    Attributes:
        xy: Body-centre position [m], shape (N, 2), float32 (the fall point on a fall).
        yaw: Heading ψ [rad], float32, in [−π, π).
        z: Foot level z_t [m], float32: the camera sits at (xy, z) + rot · (0.3, 0, 0.4) (§6), and
            the belief prior, the GT maps and the robot state read it.
        rot: Body-to-world rotation, shape (N, 3, 3), float32 (columns = body x, y, z axes).
        fall: The episode ends in a fall this step, bool.
        out_of_tile: The fall is leaving the tile, bool (only meaningful where ``fall``).
        speed: Signed speed actually travelled along the heading [m/s], float32 (robot state, §9).
        yaw_rate: Yaw rate the step produced [rad/s], float32 (robot state, §9).
    """

    xy: torch.Tensor
    yaw: torch.Tensor
    z: torch.Tensor
    rot: torch.Tensor
    fall: torch.Tensor
    out_of_tile: torch.Tensor
    speed: torch.Tensor
    yaw_rate: torch.Tensor


_STATE_KEYS = (
    "tile",
    "xy",
    "yaw",
    "z",
    "rot",
    "pan",
    "tilt",
    "gimbal_rates",
    "history",
    "t",
    "budget",
    "phi",
    "phi0",
    "marker_z",
    "episode_return",
    "phi_best",
    "stall_t",
)
_OPTIONAL_STATE = ("phi_best", "stall_t")
"""State keys added after the first exact-state layout: a state without them loads with fresh values."""
STALL_PROGRESS = 0.05
"""φ must drop this much [m] below its best value of the episode to count as progress (the
training-only stall truncation, ``EnvConfig.stall_timeout_s``)."""


def _family_tables(pool: TilePool, num_envs: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-family tile tables of ``EnvConfig.tile_sampling = 'family'``.

    Returns:
        ``(slot, tiles, count)``: the family slot of each environment, shape (N,), int64, i mod F
        over the pool's F families in index order (so the families share the environments as
        evenly as N allows); the pool indices of each family's tiles, shape (F, K), int64, padded
        with the family's first tile to K, the largest family's size; and each family's tile
        count, shape (F,), int64.
    """
    family = pool.family.cpu()
    present = torch.unique(family)  # sorted family indices (read once, at construction)
    members = [torch.nonzero(family == f)[:, 0] for f in present]
    k = max(len(m) for m in members)
    tiles = torch.stack([torch.cat([m, m[:1].repeat(k - len(m))]) for m in members])
    count = torch.tensor([len(m) for m in members], dtype=torch.int64)
    slot = torch.arange(num_envs, dtype=torch.int64) % len(members)
    dev = pool.device
    return slot.to(dev), tiles.to(dev), count.to(dev)


class NavEnv:
    """Batched goal-oriented navigation with active perception.

    Args:
        cfg: Environment configuration (``cfg.num_envs`` environments).
        tiles: A :class:`TilePool`, or solved tiles to stack into one on ``device``.
        backend: Backend (or name) for raycast and belief ops; default: the pool's backend, else
            ``get_backend()``.
        device: Torch device of every tensor the environment returns.
        seed: Seed of the episode randomisation and sensor-noise generators.
        tile_assignment: Optional tile index per environment, shape (N,), int, in [0, T): every
            episode of environment i plays tile ``tile_assignment[i]`` (evaluation protocols);
            default: each episode draws its tile as ``cfg.tile_sampling`` says (uniformly from the
            pool, or from the environment's own family).
        cuda_graphs: Run the step's core (everything before the in-place resets) as one replay of
            a CUDA graph (:mod:`leap.learn.env.graph`; docs/environment.md "Step cost"). Needs a CUDA
            device, a backend whose kernels a CUDA graph captures
            (:attr:`leap.api.Backend.cuda_graph_capturable`: warp) and NavEnv's own body (a subclass
            that replaces :meth:`_advance_body` runs eagerly); the eager step is the reference. While
            it is on, the state tensors (``env.xy``, …) are buffers updated in place by each step.

    Observation dict (per-env shapes in :attr:`observation_shapes`): ``robot`` (N, 33),
    ``privileged`` (N, 110), ``bm_fine`` / ``bm_coarse`` (N, 5, 32, 32) raw belief views
    (μ̂ [m], σ̂ [m], n_c, n_g, n_v), ``gt_fine`` / ``gt_coarse`` (N, 2, 32, 32).
    """

    action_dim = ACTION_DIM

    def __init__(
        self,
        cfg: EnvConfig,
        tiles: TilePool | Sequence[Any],
        *,
        backend: Backend | str | None = None,
        device: str | torch.device = "cpu",
        seed: int = 0,
        tile_assignment: torch.Tensor | None = None,
        cuda_graphs: bool = False,
    ) -> None:
        self._graph: StepGraph | None = None
        if not isinstance(cfg, EnvConfig):
            raise TypeError(f"cfg must be an EnvConfig, got {type(cfg).__name__}")
        self.cfg = cfg
        self.device = torch.empty(0, device=device).device  # 'cuda' → 'cuda:0', comparable with tensors'
        if isinstance(tiles, TilePool):
            if backend is not None and get_backend(backend) is not tiles.backend:
                raise ValueError(
                    f"backend {get_backend(backend).name!r} differs from the pool's "
                    f"{tiles.backend.name!r}; build the pool with the backend you step with"
                )
            if tiles.device != self.device:
                raise ValueError(f"the tile pool is on {tiles.device}, the environment on {self.device}")
            self.pool = tiles
        else:
            self.pool = TilePool.from_tiles(tiles, backend=backend, device=self.device)
        self.backend = self.pool.backend
        self.num_envs = int(cfg.num_envs)
        n, dev = self.num_envs, self.device
        self.tile_assignment = None
        if tile_assignment is not None:
            pinned = torch.as_tensor(tile_assignment, device=dev)
            if pinned.shape != (n,) or pinned.dtype not in (torch.int32, torch.int64):
                raise ValueError(
                    f"tile_assignment must be an integer tensor of shape ({n},), "
                    f"got {pinned.dtype} {tuple(pinned.shape)}"
                )
            if n and (int(pinned.min()) < 0 or int(pinned.max()) >= self.pool.num_tiles):
                raise ValueError(f"tile_assignment must lie in [0, {self.pool.num_tiles})")
            self.tile_assignment = pinned.to(torch.int64)
        self._family_slot = self._family_tiles = self._family_count = None
        if cfg.tile_sampling == "family" and self.tile_assignment is None:
            self._family_slot, self._family_tiles, self._family_count = _family_tables(self.pool, n)
            families = len(self._family_count)
            if n < families:  # environment i keeps family i mod F: families past N would never play
                raise ValueError(
                    f"num_envs must be ≥ the pool's {families} terrain families with "
                    f"tile_sampling='family' (each environment keeps one family), got {n}; use "
                    "more environments, fewer families, tile_sampling='pool' or a tile_assignment"
                )
        self.rig = CameraRig(cfg.camera, device=dev)
        self.curriculum = Curriculum(n, initial=cfg.initial_difficulty, step=cfg.curriculum_step, device=dev)
        self.actuation = Actuation.zeros(n, dev)
        self.sweep = SweepGaze(cfg, n, dev)
        seeds = np.random.SeedSequence(int(seed)).generate_state(2)
        self._rng = torch.Generator(device=dev).manual_seed(int(seeds[0]))
        self._noise_rng = torch.Generator(device=dev).manual_seed(int(seeds[1]))
        like = torch.zeros(1, device=dev) if self.backend.accepts_torch else None
        self.beliefs = {
            name: self.backend.belief_init(n, scale, like=like)
            for name, scale in (("fine", C.FINE), ("coarse", C.COARSE))
        }
        f32 = dict(dtype=torch.float32, device=dev)
        self.tile = torch.zeros(n, dtype=torch.int64, device=dev)
        self.xy = torch.zeros(n, 2, **f32)
        self.yaw = torch.zeros(n, **f32)
        self.z = torch.zeros(n, **f32)
        self.rot = torch.eye(3, **f32).repeat(n, 1, 1)
        self.pan = torch.zeros(n, **f32)
        self.tilt = torch.zeros(n, **f32)
        self.gimbal_rates = torch.zeros(n, 2, **f32)
        self.history = torch.zeros(n, obs_terms.HISTORY, 6, **f32)
        self.t = torch.zeros(n, dtype=torch.int64, device=dev)
        self.budget = torch.zeros(n, dtype=torch.int64, device=dev)
        self.phi = torch.zeros(n, **f32)
        self.phi0 = torch.zeros(n, **f32)
        self.marker_z = torch.zeros(n, **f32)
        self.episode_return = torch.zeros(n, **f32)
        self.phi_best = torch.zeros(n, **f32)
        self.stall_t = torch.zeros(n, dtype=torch.int64, device=dev)
        self._stall_steps = (
            None if cfg.stall_timeout_s is None else max(1, math.ceil(cfg.stall_timeout_s / cfg.dt - 1e-6))
        )
        if cuda_graphs:
            self._graph = StepGraph(self)

    # -- interface ------------------------------------------------------------------------------
    @property
    def observation_shapes(self) -> dict[str, tuple[int, ...]]:
        """Per-environment shape of each observation entry."""
        v = C.FINE.view
        return {
            "robot": (C.ROBOT_STATE_DIM,),
            "privileged": (C.PRIVILEGED_DIM,),
            "bm_fine": (5, v, v),
            "bm_coarse": (5, C.COARSE.view, C.COARSE.view),
            "gt_fine": (2, v, v),
            "gt_coarse": (2, C.COARSE.view, C.COARSE.view),
        }

    @property
    def difficulty(self) -> torch.Tensor:
        """Curriculum difficulty d_i, shape (N,)."""
        return self.curriculum.difficulty

    def reset(self) -> dict[str, torch.Tensor]:
        """Start a new episode in every environment; return the first observation."""
        with finite_checks(False):
            every = torch.ones(self.num_envs, dtype=torch.bool, device=self.device)
            self._start_episodes(every, torch.arange(self.num_envs, device=self.device))
            return self._observe(None)

    def step(
        self, actions: torch.Tensor
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor, dict[str, Any]]:
        """Advance every environment by one control step (dt).

        Args:
            actions: Raw actions (v, ψ̇, pan rate, tilt rate) before squashing, shape (N, 4),
                float32, finite, on :attr:`device`.

        Returns:
            ``(obs, reward, terminated, truncated, info)``: obs after the in-place resets; reward
            (N,) float32; terminated (N,) bool (success or fall); truncated (N,) bool (timeout).
            ``info``: ``final_obs`` (the observation before the resets), ``done``, ``success``,
            ``fall``, ``timeout``, ``out_of_tile`` (N,) bool; ``difficulty`` (N,) float32 (the
            finished episode's d_i, before the curriculum update), ``episode_length`` (N,) int64
            [steps], ``episode_return`` (N,) float32 (undiscounted), ``final_xy`` (N, 2) [m] and
            ``final_phi`` (N,) [m], the body position and φ before the resets — meaningful where
            ``done``; ``family`` (N,) int64, the terrain family (``leap.constants.FAMILIES`` index)
            of the step's episode, before the resets.
        """
        check_array("actions", actions, (self.num_envs, self.action_dim), "float32", finite=True)
        if actions.device != self.device:
            raise ValueError(f"actions must be on {self.device}, got {actions.device}")
        with finite_checks(False):
            return self._step(actions)

    # -- step -----------------------------------------------------------------------------------
    def _step(self, actions: torch.Tensor):
        if self._graph is not None:  # the core as a CUDA graph replay (leap.learn.env.graph)
            obs, rew, terminated, timeout, info = self._graph.core(actions)
        else:
            obs, rew, terminated, timeout, info = self._step_core(actions, self._range_noise())
        done = info["done"]
        # The step's one host sync (docs/environment.md "Step cost"): the finished environments
        # are re-rendered and re-integrated as a subset, whose size the host must know. It
        # replaces a separate `done.any()` read; a step where no episode ends costs just this.
        idx = done.nonzero()[:, 0]
        if idx.numel():
            obs = self._reset_done(
                done,
                idx,
                obs,
                success=info["success"],
                fall=info["fall"],
                timeout=timeout,
                stalled=info["stalled"],
            )
        return obs, rew, terminated, timeout, info

    def _range_noise(self) -> torch.Tensor:
        """The standard-normal range noise of the step's render of all N environments, shape (N, P),
        float32: the draw :meth:`CameraRig.render` makes from the sensor-noise generator, made before
        the step's core so that the core itself consumes no random numbers."""
        return self.rig.range_noise(self.num_envs, self._noise_rng)

    def _step_core(self, actions: torch.Tensor, noise: torch.Tensor):
        """Everything of a step up to the episode ends, for all N at once, with static shapes and no
        host sync (what ``cuda_graphs`` captures): squash, EMA, gimbal, body, φ, reward, timeouts,
        stall, history, render and belief update, observation, and ``info``.

        Args:
            actions: Raw actions, shape (N, 4), float32.
            noise: Standard-normal range noise of the render, shape (N, P), float32
                (:meth:`_range_noise`).

        Returns:
            ``(obs, reward, terminated, truncated, info)`` before the in-place resets
            (``info["final_obs"]`` is ``obs``).
        """
        cfg, pool = self.cfg, self.pool
        cmd = squash_actions(actions)
        u = self.actuation.smooth(cmd[:, :2])
        if cfg.variant is Variant.PASSIVE:
            rates = torch.zeros_like(cmd[:, 2:])
        elif cfg.variant is Variant.SWEEP:
            rates = self.sweep.rates(self.pan, self.tilt, (self.t + 1).float() * cfg.dt)
        else:
            rates = cmd[:, 2:]
        self.pan, self.tilt, self.gimbal_rates = integrate_gimbal(
            self.pan, self.tilt, rates[:, 0], rates[:, 1], cfg.dt
        )
        body = self._advance_body(u)
        self.xy, self.yaw, self.z, self.rot = body.xy, body.yaw, body.z, body.rot
        phi_prev, self.phi = self.phi, pool.phi_at(self.tile, self.xy)
        fall = body.fall
        success = is_success(self.phi) & ~fall
        rew = step_reward(phi_prev, self.phi, pool.phi_spawn[self.tile], fall)
        self.t = self.t + 1
        timeout = (self.t >= self.budget) & ~(success | fall)
        stalled = self._stalled(success | fall)
        if stalled is not None:
            timeout = timeout | stalled
        executed = torch.cat([cmd[:, :2], rates], dim=1) if cfg.history_action == "command" else actions
        new = torch.cat([executed, body.speed[:, None], body.yaw_rate[:, None]], dim=1)  # a_{t−1}, v_t, ψ̇_t
        self.history = torch.cat([new[:, None], self.history[:, :-1]], dim=1)
        self.episode_return = self.episode_return + rew

        self._sense(None, noise=noise)
        obs = self._observe(None)
        done = success | fall | timeout
        info: dict[str, Any] = {
            "final_obs": obs,
            "done": done,
            "success": success,
            "fall": fall,
            "timeout": timeout,
            "out_of_tile": body.out_of_tile,
            "difficulty": self.curriculum.difficulty.clone(),
            "episode_length": self.t.clone(),
            "episode_return": self.episode_return.clone(),
            "final_xy": self.xy.clone(),
            "final_phi": self.phi.clone(),
            "stalled": stalled if stalled is not None else torch.zeros_like(done),
            "family": pool.family[self.tile],
        }
        return obs, rew, success | fall, timeout, info

    def _stalled(self, ended: torch.Tensor) -> torch.Tensor | None:
        """The training-only stall rule (``EnvConfig.stall_timeout_s``): episodes, not otherwise
        ``ended``, whose φ has not dropped :data:`STALL_PROGRESS` below its best for the stall time.
        Updates the best φ and the stall counters; None when the rule is off."""
        if self._stall_steps is None:
            return None
        better = self.phi < self.phi_best - STALL_PROGRESS
        self.phi_best = torch.where(better, self.phi, self.phi_best)
        self.stall_t = torch.where(better, 0, self.stall_t + 1)
        return (self.stall_t >= self._stall_steps) & ~ended

    def _advance_body(self, u: torch.Tensor) -> BodyAdvance:
        """Move the body by one control step under the smoothed command ``u`` (the body model).

        The hook that :meth:`_step` calls between the gimbal and the reward; everything after it
        reads only the returned :class:`BodyAdvance`, so a subclass can put another body under
        the same policy, camera, belief maps and reward (``leap.go2.fullbody``: the Go2 in MuJoCo).
        It runs before ``self.xy``, ``self.yaw``, ``self.z`` and ``self.rot`` are overwritten (they
        hold the previous step's pose) and must not overwrite them itself.

        This default is the §6 kinematic body: the unicycle with the blocked and fall rules
        (:func:`integrate_body`), z_t = h at the centre cell (off the tile, i.e. a fall, the last
        foot level is kept), the attitude from the footprint-averaged normal
        (:func:`body_attitude`), and the commanded ψ̇ as the yaw rate produced.

        Args:
            u: Smoothed body command (v [m/s], ψ̇ [rad/s]), shape (N, 2), float32.
        """
        pool = self.pool
        body = integrate_body(pool, self.tile, self.xy, self.yaw, u[:, 0], u[:, 1], dt=self.cfg.dt)
        z = pool.height_at(self.tile, body.xy)
        return BodyAdvance(
            xy=body.xy,
            yaw=body.yaw,
            z=torch.where(torch.isnan(z), self.z, z),  # off the tile (a fall): keep the last foot level
            rot=body_attitude(pool, self.tile, body.xy, body.yaw),
            fall=body.fall,
            out_of_tile=body.out_of_tile,
            speed=body.speed,
            yaw_rate=u[:, 1],
        )

    def _reset_done(
        self,
        done: torch.Tensor,
        idx: torch.Tensor,
        obs: dict[str, torch.Tensor],
        *,
        success: torch.Tensor,
        fall: torch.Tensor,
        timeout: torch.Tensor,
        stalled: torch.Tensor,
    ) -> dict[str, torch.Tensor]:
        """Curriculum update and in-place restart of the finished environments ``idx`` (= the
        indices of ``done``); returns a copy of ``obs`` with their rows replaced. A stalled episode
        (training-only truncation) counts as a struggling failure."""
        self.curriculum.update(
            done,
            success=success,
            struggle=struggling(fall=fall, timeout=timeout, phi_end=self.phi, phi0=self.phi0) | stalled,
        )
        self._start_episodes(done, idx)
        fresh = self._observe(idx)
        obs = {k: v.clone() for k, v in obs.items()}
        for k, v in fresh.items():
            obs[k][idx] = v
        return obs

    # -- episodes -------------------------------------------------------------------------------
    def _spawn_points(self, tile: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """Spawn positions [m], (N, 2), of new episodes on ``tile`` (N,): the chain point at the
        curriculum's difficulty (§5). Only rows ``idx`` are used; a subclass may move them (the
        full-body evaluation puts the Go2's footprint on level ground, :mod:`leap.go2.fullbody`).
        """
        return self.pool.chain_point(tile, self.curriculum.difficulty)

    def _start_episodes(self, mask: torch.Tensor, idx: torch.Tensor) -> None:
        """New episodes for the environments in ``mask`` (N,) bool, whose indices are ``idx``
        (K,) int64 (``mask.nonzero()``, which the caller has already read).

        Every random draw is made for all N environments and kept where ``mask`` holds (a
        ``torch.where`` per field, so no boolean indexing). Only the first image and belief
        update run on the subset ``idx``.
        """
        cfg, pool, g, n, dev = self.cfg, self.pool, self._rng, self.num_envs, self.device
        if self._family_slot is None:  # uniform over the pool
            tile = torch.randint(pool.num_tiles, (n,), generator=g, device=dev)  # drawn even when pinned,
        else:  # uniform within the environment's family (EnvConfig.tile_sampling = 'family')
            count = self._family_count[self._family_slot]
            k = torch.minimum((torch.rand(n, generator=g, device=dev) * count).long(), count - 1)
            tile = self._family_tiles[self._family_slot, k]
        if self.tile_assignment is not None:  # so pinning leaves every other draw unchanged
            tile = self.tile_assignment
        yaw = -math.pi + 2 * math.pi * torch.rand(n, generator=g, device=dev)  # ψ0 ~ U[−π, π)
        lo, hi = cfg.goal_height_range
        lift = lo + (hi - lo) * torch.rand(n, generator=g, device=dev)
        self.actuation.resample(mask, g)
        self.sweep.resample(mask, g)

        def keep(new, old):
            m = mask.reshape(mask.shape + (1,) * (old.dim() - 1))
            return torch.where(m, new, old)

        self.tile = keep(tile, self.tile)
        self.xy = keep(self._spawn_points(self.tile, idx), self.xy)
        self.yaw = keep(yaw, self.yaw)
        self.z = keep(pool.height_at(self.tile, self.xy, outside=0.0), self.z)
        self.rot = keep(body_attitude(pool, self.tile, self.xy, self.yaw), self.rot)
        self.marker_z = keep(pool.goal_z[self.tile] + lift, self.marker_z)
        if cfg.variant is Variant.SWEEP:  # the sweep starts on its trajectory (gaze.py)
            pan0, tilt0 = self.sweep.target(torch.zeros(n, device=dev))
            pan0, tilt0 = pan0.clamp(-C.PAN_LIMIT, C.PAN_LIMIT), tilt0.clamp(-C.TILT_LIMIT, C.TILT_LIMIT)
        else:
            pan0 = tilt0 = 0.0
        # Zeros as Python scalars: torch.where fills a 0-dim tensor, not a full-size zeros_like.
        self.pan = keep(pan0, self.pan)
        self.tilt = keep(tilt0, self.tilt)
        self.gimbal_rates = keep(0.0, self.gimbal_rates)
        self.history = keep(0.0, self.history)
        self.t = keep(0, self.t)
        self.episode_return = keep(0.0, self.episode_return)
        phi = pool.phi_at(self.tile, self.xy)
        self.phi = keep(phi, self.phi)
        self.phi0 = keep(phi, self.phi0)
        self.phi_best = keep(phi, self.phi_best)
        self.stall_t = keep(0, self.stall_t)
        phi_star = pool.phi_spawn[self.tile]
        phi_budget = torch.where(torch.isfinite(self.phi0), self.phi0, phi_star)  # guard a spawn in F
        self.budget = keep(time_budget_steps(phi_budget, phi_star, cfg.dt), self.budget)
        self._sense(idx, reset=True)

    # -- sensing and observation ----------------------------------------------------------------
    def _goals(self, idx: torch.Tensor | None) -> torch.Tensor:
        tile = self._take(self.tile, idx)
        gxy = self.pool.goal_xy[tile]
        radius = torch.full_like(gxy[:, :1], C.GOAL_RADIUS)
        return torch.cat([gxy, self._take(self.marker_z, idx)[:, None], radius], dim=1)

    @staticmethod
    def _take(x: torch.Tensor, idx: torch.Tensor | None) -> torch.Tensor:
        return x if idx is None else x[idx]

    def _sense(
        self, idx: torch.Tensor | None, *, reset: bool = False, noise: torch.Tensor | None = None
    ) -> None:
        """Render at the current pose and update both belief maps of ``idx`` (None = all).

        With ``reset``, those grids are first cleared and centred on the agent (§8). ``noise``: the
        render's range noise (:meth:`CameraRig.render`); None draws it from the sensor-noise generator.
        """
        if idx is not None and idx.numel() == 0:
            return
        tk = lambda x: self._take(x, idx)  # noqa: E731
        tile, xy = tk(self.tile), tk(self.xy)
        body_xyz = torch.cat([xy, tk(self.z)[:, None]], dim=1)
        origin, rot = camera_pose(body_xyz, tk(self.rot), tk(self.pan), tk(self.tilt))
        frame = self.rig.render(
            self.backend, self.pool.scene, tile, origin, rot, self._goals(idx), self._noise_rng, noise=noise
        )
        arrays = dict(
            agent_xy=xy,
            points=frame.points,
            point_mask=frame.point_mask,
            goal_points=frame.goal_points,
            goal_mask=frame.goal_mask,
        )
        if not self.backend.accepts_torch:
            arrays = {k: v.cpu().numpy() for k, v in arrays.items()}
        for state in self.beliefs.values():
            sub = self._belief_subset(state, idx)
            if reset:
                mask = (
                    np.ones(sub.num_envs, bool)
                    if not self.backend.accepts_torch
                    else torch.ones(sub.num_envs, dtype=torch.bool, device=self.device)
                )
                self.backend.belief_reset(sub, mask, arrays["agent_xy"])
            self.backend.belief_update(sub, **arrays)
            if idx is not None:
                j = idx if self.backend.accepts_torch else idx.cpu().numpy()
                state.stats[j] = sub.stats
                state.origin[j] = sub.origin

    def _belief_subset(self, state: BeliefState, idx: torch.Tensor | None) -> BeliefState:
        if idx is None:
            return state
        j = idx if self.backend.accepts_torch else idx.cpu().numpy()
        return BeliefState(scale=state.scale, stats=state.stats[j], origin=state.origin[j])

    def _observe(self, idx: torch.Tensor | None) -> dict[str, torch.Tensor]:
        """The observation dict of ``idx`` (None = all), from the current state."""
        cfg, pool = self.cfg, self.pool
        tk = lambda x: self._take(x, idx)  # noqa: E731
        tile, xy, yaw, z, rot = tk(self.tile), tk(self.xy), tk(self.yaw), tk(self.z), tk(self.rot)
        cam_dir = optical_axis(tk(self.pan), tk(self.tilt))
        gravity = -rot[:, 2, :]  # R_bodyᵀ · (0, 0, −1)
        robot = obs_terms.robot_state(tk(self.history), cam_dir, tk(self.gimbal_rates), z, gravity)
        goal_xy = pool.goal_xy[tile]
        goal_rel = torch.cat(
            [obs_terms.yaw_frame(yaw, goal_xy - xy), (tk(self.marker_z) - z)[:, None]], dim=1
        )
        priv = obs_terms.privileged_vector(
            family=pool.family[tile],
            instance=pool.instance[tile],
            difficulty=tk(self.curriculum.difficulty),
            phi=tk(self.phi),
            phi_star=pool.phi_spawn[tile],
            goal_rel=goal_rel,
            phi_clip=cfg.phi_ratio_clip,
        )
        out = {"robot": robot, "privileged": priv}
        gt = obs_terms.gt_maps_scales(  # both scales in one batch (same view size)
            pool, tile, xy, yaw, z, goal_xy, (C.FINE, C.COARSE), height_clip=cfg.gt_height_clip
        )
        for name, gt_map in zip(("fine", "coarse"), gt, strict=True):
            out[f"bm_{name}"] = self._belief_view(self._belief_subset(self.beliefs[name], idx), xy, yaw, z)
            out[f"gt_{name}"] = gt_map
        return out

    def _belief_view(
        self, state: BeliefState, xy: torch.Tensor, yaw: torch.Tensor, z: torch.Tensor
    ) -> torch.Tensor:
        return obs_terms.belief_view(self.backend, state, xy, yaw, z)

    # -- checkpointing --------------------------------------------------------------------------
    def state_dict(self, *, episodes: bool = True) -> dict[str, Any]:
        """The environment's state (all copies).

        Args:
            episodes: True: everything needed to continue exactly — episode state, actuation, sweep
                phases, curriculum, belief grids and both generators' states (≈ 0.6 GB at 4096 envs of
                the paper preset, mostly belief grids). False: only the curriculum (each env's
                difficulty) and the generators, a few kB; after :meth:`load_state_dict` of such a state
                the caller starts fresh episodes with :meth:`reset`, at the saved difficulties.
        """
        d: dict[str, Any] = {
            "episodes": episodes,
            "num_envs": self.num_envs,
            "num_tiles": self.pool.num_tiles,
        }
        d["curriculum"] = self.curriculum.state_dict()
        d["rng"] = self._rng.get_state().clone()
        d["noise_rng"] = self._noise_rng.get_state().clone()
        if not episodes:
            return d
        d |= {k: getattr(self, k).clone() for k in _STATE_KEYS}
        d["actuation"] = self.actuation.state_dict()
        d["sweep_phase"] = self.sweep.phase.clone()
        d["beliefs"] = {
            name: {
                "stats": torch.as_tensor(
                    np.array(s.stats) if isinstance(s.stats, np.ndarray) else s.stats.clone()
                ),
                "origin": torch.as_tensor(
                    np.array(s.origin) if isinstance(s.origin, np.ndarray) else s.origin.clone()
                ),
            }
            for name, s in self.beliefs.items()
        }
        return d

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict` (same number of envs; an exact state also the same tile pool
        size). After one taken with ``episodes=False``, call :meth:`reset` before stepping; such a
        state holds per-env difficulties only, so it also loads into an env with another tile pool
        (e.g. more seeds per family)."""
        exact = d.get("episodes", True)
        if int(d["num_envs"]) != self.num_envs or (exact and int(d["num_tiles"]) != self.pool.num_tiles):
            raise ValueError(
                f"state is for {d['num_envs']} envs on {d['num_tiles']} tiles; this environment "
                f"has {self.num_envs} envs on {self.pool.num_tiles} tiles"
            )
        self.curriculum.load_state_dict(d["curriculum"])
        self._rng.set_state(d["rng"].clone())
        self._noise_rng.set_state(d["noise_rng"].clone())
        if not exact:
            return
        for k in _STATE_KEYS:
            cur = getattr(self, k)
            if k in _OPTIONAL_STATE and k not in d:
                continue
            v = torch.as_tensor(d[k]).to(device=self.device, dtype=cur.dtype)
            if v.shape != cur.shape:
                raise ValueError(f"state[{k!r}] must have shape {tuple(cur.shape)}, got {tuple(v.shape)}")
            setattr(self, k, v.clone())
        self.actuation.load_state_dict(d["actuation"])
        self.sweep.phase = torch.as_tensor(d["sweep_phase"]).to(self.device).clone()
        for name, s in self.beliefs.items():
            for key in ("stats", "origin"):
                v = d["beliefs"][name][key]
                if isinstance(getattr(s, key), np.ndarray):
                    setattr(s, key, v.cpu().numpy().copy())
                else:
                    setattr(s, key, v.to(self.device).clone())
