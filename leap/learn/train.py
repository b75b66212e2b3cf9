"""``leap-train``: PPO training of the LEAP navigation policy (SPEC §10; docs/training.md).

    leap-train --preset cpu                      # a small run on the CPU
    leap-train --preset paper --variant gt       # the paper's gt run (400 M steps) on one GPU
    torchrun --nproc-per-node 4 -m leap.learn.train --preset paper    # 4 GPUs, 4 × 4096 envs

Per iteration: a rollout of ``rollout`` steps per environment (no gradients, optional bf16
autocast), GAE with truncation bootstrap, a PPO update, logging, and every ``checkpoint_every``
iterations an atomic checkpoint that lets ``--resume`` continue exactly.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

import torch
from torch import Tensor
from torch.profiler import record_function

from leap import constants as C
from leap._arrays import finite_checks
from leap._io import remove_stale_temps, truncate_jsonl
from leap.learn import checkpoint as ckpt
from leap.learn import distributed as D
from leap.learn.config import PRESETS, TrainConfig
from leap.learn.policy import ACTION_DIM, VARIANTS, ActorCritic, validate_obs
from leap.learn.ppo import PPO, NonFiniteLossError
from leap.learn.storage import RolloutStorage

RANK_SEED_OFFSET = 1000
"""Rank r's environments are seeded with ``seed + RANK_SEED_OFFSET · r``."""
CHECKPOINT_NAME = "checkpoint.pt"
"""File name of the rolling checkpoint inside ``log_dir``."""
VALIDATION_LOG_NAME = "validation.jsonl"
"""The validation results of a run (:mod:`leap.learn.validation`) inside ``log_dir``."""
COMPACT_CHECKPOINT_NAME = "checkpoint.compact.pt"
"""Written next to an exact checkpoint when ``TrainConfig.compact_copy`` is set (docs/training.md)."""


class Env(Protocol):
    """The part of ``leap.learn.env.NavEnv`` that training uses."""

    num_envs: int
    observation_shapes: dict[str, tuple[int, ...]]

    def reset(self) -> dict[str, Tensor]: ...
    def step(self, actions: Tensor) -> tuple[dict[str, Tensor], Tensor, Tensor, Tensor, dict[str, Any]]: ...
    def state_dict(self, *, episodes: bool = True) -> dict: ...
    def load_state_dict(self, state: dict) -> None: ...


EnvFactory = Callable[[TrainConfig, torch.device, int], Env]
"""Builds the environment of one process: ``(config, device, env_seed) -> env``."""


class NonFiniteRolloutError(FloatingPointError):
    """The environment produced a NaN/inf reward or the critic a NaN/inf value during a rollout."""


def build_tiles(cfg: TrainConfig, device: torch.device | str | None = None) -> list:
    """Load (or generate, solve and cache) the tile pool: ``families × tile_seeds`` at ``tile_resolution``;
    cache misses are solved on ``device`` (the training device)."""
    from leap.terrain.cache import load_or_solve_many

    requests = [(family, seed) for family in cfg.families for seed in cfg.tile_seeds]
    return load_or_solve_many(
        requests,
        resolution=cfg.tile_resolution,
        backend=cfg.backend,
        device=None if device is None else str(device),
    )


def navenv_factory(cfg: TrainConfig, device: torch.device, env_seed: int) -> Env:
    """The real environment: :class:`leap.learn.env.NavEnv` over :func:`build_tiles`; with
    ``cfg.cuda_graphs`` its step's core is a CUDA graph replay too (``NavEnv(cuda_graphs=True)``)."""
    from leap.learn.env import NavEnv

    return NavEnv(
        cfg.env_config(),
        build_tiles(cfg, device),
        backend=cfg.backend,
        device=str(device),
        seed=env_seed,
        cuda_graphs=cfg.cuda_graphs,
    )


@dataclass(frozen=True, kw_only=True)
class TrainResult:
    """What a finished (or stopped) :func:`train` call leaves behind."""

    iteration: int
    """Iterations completed in total (including those before a resume)."""
    global_step: int
    """Environment steps taken in total over all processes."""
    policy: ActorCritic
    """The trained policy (on the training device)."""
    stats: dict[str, float]
    """Metrics of the last iteration."""
    checkpoint: Path | None
    """The last checkpoint written (rank 0), if any."""


class _JsonlLog:
    """A JSON-lines log of one record per line, each with its global ``step``, flushed per line.

    Opened at the step a run starts from (``resumed_at``), it first drops the records past that step
    (a torn last line included) that a killed run logged and this run repeats."""

    def __init__(self, path: Path, resumed_at: int | None = None) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        if resumed_at is not None:
            truncate_jsonl(path, "step", resumed_at)
        self._file = open(path, "a")  # closed in close()

    def log(self, record: dict) -> None:
        self._file.write(json.dumps(record) + "\n")
        self._file.flush()

    def close(self) -> None:
        self._file.close()


class _ValidationLog(_JsonlLog):
    """``<log_dir>/validation.jsonl``: one line per validation (step, iteration and the ``val/`` scalars),
    written whether or not TensorBoard is installed."""

    def __init__(self, log_dir: Path, resumed_at: int | None = None) -> None:
        super().__init__(log_dir / VALIDATION_LOG_NAME, resumed_at)

    def log(self, stats: dict[str, float], step: int, iteration: int) -> None:
        super().log({"step": step, "iteration": iteration, **stats})


class _MetricLog:
    """TensorBoard scalars, or ``metrics.jsonl`` when tensorboard is not installed."""

    def __init__(self, log_dir: Path, resumed_at: int | None = None) -> None:
        """``resumed_at``: the global step this run starts from (the resumed checkpoint's; 0 for a fresh
        run). A run killed between two checkpoints (or before its first) logged steps past it that this
        run repeats; they are dropped (TensorBoard's ``purge_step``, or the lines of ``metrics.jsonl``,
        a torn last line included), so each step is in the log once."""
        log_dir.mkdir(parents=True, exist_ok=True)
        try:
            from torch.utils.tensorboard import SummaryWriter

            purge = None if resumed_at is None else resumed_at + 1
            self._tb = SummaryWriter(str(log_dir), purge_step=purge)
            self._jsonl = None
        except ImportError:
            print(
                f"leap-train: tensorboard is not installed; logging to {log_dir / 'metrics.jsonl'}",
                file=sys.stderr,
            )
            self._tb = None
            self._jsonl = _JsonlLog(log_dir / "metrics.jsonl", resumed_at)

    def log(self, stats: dict[str, float], step: int) -> None:
        if self._tb is not None:
            for k, v in stats.items():
                self._tb.add_scalar(k, v, step)
        else:
            self._jsonl.log({"step": step, **stats})

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()
        else:
            self._jsonl.close()


def _final_values(forward, info: dict, idx: Tensor, n: int, device: torch.device) -> Tensor | None:
    """V(final_obs) of the truncated environments ``idx`` (zeros elsewhere), or None if none."""
    if idx.numel() == 0:
        return None
    final_obs = {k: v[idx] for k, v in info["final_obs"].items()}
    out = torch.zeros(n, device=device)
    out[idx] = forward(final_obs)[1].float()
    return out


def train(
    cfg: TrainConfig,
    *,
    env_factory: EnvFactory | None = None,
    dist_info: D.DistInfo | None = None,
    on_iteration: Callable[[int, dict[str, float]], None] | None = None,
) -> TrainResult:
    """Train (or resume training) a policy as described by ``cfg``.

    The steps: :func:`_build_learner` (policy, PPO), :func:`_starting_point` (``--init-from`` /
    ``--resume``), :func:`_build_env` (environment, storage, generators, first observation), then per
    iteration :func:`_iteration` (rollout and update), :meth:`_Logs.report` (validation, logs,
    progress) and, every ``checkpoint_every`` iterations or when stopping, :func:`_save`.

    Args:
        cfg: The run configuration.
        env_factory: Builds this process's environment; default :func:`navenv_factory`.
        dist_info: Process-group membership; default: read from torchrun's environment.
        on_iteration: Called on rank 0 after every iteration with (iteration, the logged statistics:
            losses, episode statistics, ``steps_per_s``, ``rollout_s``, ``update_s``); ``leap-bench
            train`` times training with it.

    Returns:
        The final :class:`TrainResult`.

    Raises:
        NonFiniteLossError, NonFiniteRolloutError: training diverged; the last good checkpoint
            is kept untouched and the message names the loss (or rollout quantity) and iteration.
    """
    t_start = time.perf_counter()
    info = dist_info or D.init_distributed(cfg.device)
    device = D.rank_device(cfg.device, info)
    log_dir = Path(cfg.log_dir)
    ckpt_path = log_dir / CHECKPOINT_NAME

    run = _build_learner(cfg, info, device)
    resume_state = _starting_point(run)
    if run.start >= run.num_iterations:  # a finished run: nothing to build or train (main says so)
        return TrainResult(
            iteration=run.start, global_step=run.global_step, policy=run.policy, stats={}, checkpoint=None
        )
    _build_env(run, env_factory or navenv_factory, resume_state)
    del resume_state
    logs = _Logs(run, log_dir)

    stats: dict[str, float] = {}
    last_ckpt: Path | None = None
    iteration = run.start
    clock = _SliceClock()
    t_loop = time.perf_counter()
    try:
        while iteration < run.num_iterations:
            t0 = time.perf_counter()
            stats = _iteration(run, iteration)
            t1 = time.perf_counter()
            iteration += 1
            logs.report(iteration, stats, on_iteration, t_start=t_start, t_loop=t_loop)
            clock.took(t0, t1, time.perf_counter(), validated=logs.validates(iteration))
            stopping = cfg.stop_after is not None and iteration - run.start >= cfg.stop_after
            if cfg.time_budget_s is not None and not stopping:
                end_s = time.perf_counter() - t_start + clock.next_s(validates=logs.validates(iteration + 1))
                stopping = _out_of_time(end_s, cfg.time_budget_s, device, info)
            if iteration % cfg.checkpoint_every == 0 or iteration == run.num_iterations or stopping:
                t_save = time.perf_counter()
                last_ckpt = _save(run, iteration, log_dir)
                clock.save_s = time.perf_counter() - t_save
            if stopping:
                break
    except (NonFiniteLossError, NonFiniteRolloutError) as e:
        if info.is_main:
            kept = (
                f"last good checkpoint kept: {ckpt_path}"
                if ckpt_path.exists()
                else "no checkpoint was written yet"
            )
            print(f"leap-train: stopping, training diverged: {e}. {kept}", file=sys.stderr)
        raise
    finally:
        logs.close()
    return TrainResult(
        iteration=iteration, global_step=run.global_step, policy=run.policy, stats=stats, checkpoint=last_ckpt
    )


@dataclass
class _SliceClock:
    """What the last iterations took, for ``--time-budget-s``: a run stops before an iteration that
    would end past the budget, and the next one is expected to take what the last one did (rollout,
    update and logging), plus the last validation's time when it validates, plus the last
    checkpoint's time (the checkpoint the stop writes)."""

    iteration_s: float = 0.0
    validation_s: float = 0.0
    save_s: float = 0.0

    def took(self, t0: float, t1: float, t2: float, *, validated: bool) -> None:
        """Record an iteration: its rollout and update from ``t0`` to ``t1``, its report (with the
        validation when ``validated``) from ``t1`` to ``t2``."""
        if validated:
            self.iteration_s, self.validation_s = t1 - t0, t2 - t1
        else:
            self.iteration_s = t2 - t0

    def next_s(self, *, validates: bool) -> float:
        """The expected time from now to the end of the next iteration and its checkpoint."""
        return self.iteration_s + (self.validation_s if validates else 0.0) + self.save_s


@dataclass(kw_only=True, eq=False)
class _Run:
    """The state of one :func:`train` call that its steps share (this process's part of the run)."""

    cfg: TrainConfig
    info: D.DistInfo
    device: torch.device
    policy: ActorCritic
    forward: Callable
    """The policy's forward pass (``torch.compile``-d with ``cfg.compile``)."""
    ppo: PPO
    num_iterations: int
    start: int = 0
    """The iteration the run starts from (a resumed or warm-started run's)."""
    global_step: int = 0
    """Environment steps taken so far over all processes."""
    pretrained_steps: int = 0
    """Steps of a warm start's weights that do not count in ``global_step``."""
    env: Env | None = None
    storage: RolloutStorage | None = None
    gens: dict[str, torch.Generator] = field(default_factory=dict)
    """``sample`` (actions, on the device) and ``shuffle`` (minibatches, on the CPU)."""
    obs: dict[str, Tensor] = field(default_factory=dict)
    """The observation the next rollout starts from."""
    norm_reduce: Callable[[Tensor], Tensor] | None = None
    """How the running input statistics are reduced over ranks (None: one process)."""


def _build_learner(cfg: TrainConfig, info: D.DistInfo, device: torch.device) -> _Run:
    """The policy (seeded identically on every rank, then broadcast anyway) and its PPO."""
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)  # identical policy init on every rank (then broadcast anyway)
    policy = ActorCritic(variant=cfg.variant, config=cfg.policy).to(device)
    D.broadcast_module(policy, info)
    forward = torch.compile(policy) if cfg.compile else policy
    ppo = PPO(
        policy,
        cfg.ppo(),
        num_iterations=cfg.schedule_iterations(info.world_size),
        forward=forward,
        dist_info=info,
        autocast_dtype=torch.bfloat16 if cfg.bf16 else None,
        cuda_graphs=cfg.cuda_graphs,
    )
    n = cfg.num_iterations(info.world_size)
    return _Run(cfg=cfg, info=info, device=device, policy=policy, forward=forward, ppo=ppo, num_iterations=n)


def _starting_point(run: _Run) -> dict | None:
    """Load ``--init-from`` weights and ``--resume`` state into the run; returns the resumed checkpoint.

    Both files are read and checked before the environment is built (solving tiles can take
    minutes): a wrong file fails at once, before anything is written.
    """
    cfg, info = run.cfg, run.info
    resume_state = None
    if cfg.init_from is not None:
        run.pretrained_steps = _init_weights(run.policy, cfg)
        if not cfg.restart_schedules:
            # A warm start continues the schedules (and the budget) where its weights left them.
            run.start = run.pretrained_steps // cfg.steps_per_iteration(info.world_size)
            if run.start >= run.num_iterations:
                raise ckpt.CheckpointError(
                    f"init_from={cfg.init_from!r} was trained for {run.pretrained_steps} steps, the whole "
                    f"budget total_steps={cfg.total_steps}: raise --total-steps, or pass "
                    "--restart-schedules to start the schedules again"
                )
            # The run continues the loaded one: its steps count in global_step, not as a warm start.
            run.global_step, run.pretrained_steps = run.pretrained_steps, 0
    if cfg.resume is not None:
        # Loaded on the CPU: RNG states must stay CPU tensors; load_state_dict moves the rest.
        resume_state = ckpt.load_checkpoint(cfg.resume, map_location="cpu")
        _check_compatible(resume_state, cfg, info)
        try:
            run.policy.load_state_dict(resume_state["policy"])
            run.ppo.load_state_dict(resume_state["ppo"])
            run.start, run.global_step = int(resume_state["iteration"]), int(resume_state["global_step"])
            run.pretrained_steps = int(resume_state.get("pretrained_steps", 0))
        except (RuntimeError, KeyError, TypeError, ValueError, IndexError) as e:
            raise ckpt.CheckpointError(
                f"cannot resume from {cfg.resume!r}: its state does not fit this run ({ckpt.error_line(e)})"
            ) from None
    return resume_state


def _build_env(run: _Run, env_factory: EnvFactory, resume_state: dict | None) -> None:
    """This process's environment, rollout storage and generators, and the first observation
    (the resumed episodes in flight for an exact resume, else fresh ones)."""
    cfg, info, device = run.cfg, run.info, run.device
    # Rank 0 builds its environment first (generating and solving tiles on a cache miss); the
    # other ranks then read the filled cache instead of solving the same tiles concurrently.
    if not info.is_main:
        D.barrier(info)
    env = env_factory(cfg, device, cfg.seed + RANK_SEED_OFFSET * info.rank)
    if info.is_main:
        D.barrier(info)
    if env.num_envs != cfg.num_envs:
        raise ValueError(
            f"env_factory built {env.num_envs} environments, config asks num_envs={cfg.num_envs}"
        )
    run.env = env
    run.storage = RolloutStorage(
        num_steps=cfg.rollout,
        num_envs=cfg.num_envs,
        obs_shapes=env.observation_shapes,
        action_dim=ACTION_DIM,
        device=device,
    )
    run.gens = {
        "sample": torch.Generator(device=device).manual_seed(cfg.seed + 1 + info.rank),
        "shuffle": torch.Generator().manual_seed(cfg.seed + 2 + info.rank),
    }
    if resume_state is not None:
        mine = resume_state["ranks"][info.rank]
        env.load_state_dict(mine["env"])
        ckpt.set_rng_state(mine["rng"], run.gens)
        if "obs" in mine:  # exact resume: continue the episodes in flight
            run.obs = {k: v.to(device) for k, v in mine["obs"].items()}
        else:  # compact checkpoint (exact_resume=False): fresh episodes at the saved curriculum
            run.obs = env.reset()
    else:
        run.obs = env.reset()
    validate_obs(run.obs, name="env.reset()")
    run.norm_reduce = (lambda t: D.all_reduce_mean(t, info)) if info.enabled else None


def _iteration(run: _Run, iteration: int) -> dict[str, float]:
    """One training iteration: a rollout, its returns, the PPO update; returns its statistics."""
    cfg, info, storage = run.cfg, run.info, run.storage
    t0 = time.perf_counter()
    with record_function("leap.rollout"):  # the phases of leap.bench.profile.PHASES
        run.obs, episode = _rollout(
            run.env,
            run.forward,
            run.policy,
            storage,
            run.obs,
            cfg,
            run.gens["sample"],
            run.ppo.autocast,
            run.device,
            run.norm_reduce,
        )
    with record_function("leap.returns"):
        with torch.no_grad(), run.ppo.autocast():
            last_values = run.forward(run.obs)[1].float()
        storage.compute_returns(last_values, gamma=cfg.gamma, lam=cfg.lam)
        _check_rollout(storage, iteration, info, actions_finite=episode["actions_finite"])
    t1 = time.perf_counter()
    with record_function("leap.update"):
        stats = run.ppo.update(storage, iteration, generator=run.gens["shuffle"])
    t2 = time.perf_counter()
    storage.clear()
    run.global_step += cfg.rollout * cfg.num_envs * info.world_size
    stats.update(_episode_stats(episode, info))
    stats.update(
        steps_per_s=cfg.rollout * cfg.num_envs * info.world_size / (t2 - t0),
        rollout_s=t1 - t0,
        update_s=t2 - t1,
    )
    return stats


class _Logs:
    """What a run reports on rank 0: metrics, validation (and its log) and the progress bar.

    A fresh run starts its logs at step 0 too: a run killed before its first checkpoint left lines
    (maybe a torn one) that this run repeats, and appending after them would log steps twice.
    """

    def __init__(self, run: _Run, log_dir: Path) -> None:
        cfg, info = run.cfg, run.info
        self.run = run
        self.metric_log = _MetricLog(log_dir, run.global_step) if info.is_main else None
        self.bar = (
            _progress_bar(cfg, run.num_iterations, run.start) if info.is_main and cfg.progress else None
        )
        self.validator = None
        if cfg.validate_every and info.is_main:
            from leap.learn.validation import Validator

            self.validator = Validator(cfg, run.device, seed=cfg.seed)
        self.val_log = _ValidationLog(log_dir, run.global_step) if self.validator else None

    def validates(self, iteration: int) -> bool:
        """Whether the report after ``iteration`` runs a validation (every ``validate_every``
        iterations and after the run's last)."""
        every = self.run.cfg.validate_every
        return bool(every) and (iteration % every == 0 or iteration == self.run.num_iterations)

    def validate(self, iteration: int) -> dict[str, float]:
        """The validation statistics (rank 0; {} on the others), logged; collective (a barrier)."""
        run = self.run
        if self.validator is None:
            D.barrier(run.info)
            return {}
        out = self.validator.run(run.policy, run.forward, run.ppo.autocast)
        self.val_log.log(out, run.global_step, iteration)
        D.barrier(run.info)
        return out

    def report(
        self,
        iteration: int,
        stats: dict[str, float],
        on_iteration: Callable[[int, dict[str, float]], None] | None,
        *,
        t_start: float,
        t_loop: float,
    ) -> None:
        """After ``iteration``: validate when due (into ``stats``), log, call back, advance the bar."""
        run, cfg = self.run, self.run.cfg
        if self.validates(iteration):
            stats.update(self.validate(iteration))
        if self.metric_log is not None:
            self.metric_log.log(stats, run.global_step)
        if on_iteration is not None and run.info.is_main:
            on_iteration(iteration, dict(stats))
        if self.bar is not None:
            if cfg.time_budget_s is not None:  # the ETA of the iterations the budget allows
                now = time.perf_counter()
                self.bar.total = _budget_total(
                    run.num_iterations,
                    iteration,
                    (now - t_loop) / (iteration - run.start),
                    cfg.time_budget_s - (now - t_start),
                )
            self.bar.update(1)
            self.bar.set_postfix(
                sps=f"{stats['steps_per_s']:.0f}",
                success=f"{stats['success_rate']:.2f}",
                difficulty=f"{stats['difficulty']:.2f}",
                refresh=False,
            )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        if self.metric_log is not None:
            self.metric_log.close()
        if self.val_log is not None:
            self.val_log.close()


def _save(run: _Run, iteration: int, log_dir: Path) -> Path | None:
    """Checkpoint after ``iteration`` (collective: every rank contributes its state); returns the
    path rank 0 wrote (None on the others)."""
    cfg, info = run.cfg, run.info

    def gather_ranks(exact: bool) -> list | None:
        rank_state = {"env": run.env.state_dict(episodes=exact), "rng": ckpt.rng_state(run.gens)}
        if exact:
            rank_state["obs"] = run.obs
        return D.gather_objects(_to_cpu(rank_state), info)

    ranks = gather_ranks(cfg.exact_resume)
    compact_ranks = gather_ranks(False) if cfg.exact_resume and cfg.compact_copy else None
    path = None
    if info.is_main:
        state = {
            "iteration": iteration,
            "global_step": run.global_step,
            "pretrained_steps": run.pretrained_steps,
            "world_size": info.world_size,
            "num_envs": cfg.num_envs,
            "rollout": cfg.rollout,
            "variant": cfg.variant,
            "config": repr(cfg),  # for people reading the file
            "train_config": cfg,  # the object itself, for leap-eval and tools
            "policy": run.policy.state_dict(),
            "ppo": run.ppo.state_dict(),
        }
        path = ckpt.save_checkpoint(log_dir / CHECKPOINT_NAME, state | {"ranks": ranks})
        if compact_ranks is not None:
            ckpt.save_checkpoint(log_dir / COMPACT_CHECKPOINT_NAME, state | {"ranks": compact_ranks})
    D.barrier(info)
    return path


def _progress_bar(cfg: TrainConfig, total: int, initial: int):
    """The tqdm bar of rank 0 (iterations)."""
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="it", dynamic_ncols=True, desc=f"leap-train {cfg.variant}")


def _budget_total(num_iterations: int, iteration: int, iteration_s: float, budget_left_s: float) -> int:
    """The iteration a run at ``iteration`` will stop after: ``num_iterations``, or sooner when
    ``--time-budget-s`` binds (it stops before an iteration that would end past the budget), at
    ``iteration_s`` seconds an iteration with ``budget_left_s`` seconds of the budget left."""
    if budget_left_s <= 0:
        return iteration
    if iteration_s <= 0:
        return num_iterations
    return min(num_iterations, iteration + math.floor(budget_left_s / iteration_s))


def _out_of_time(end_s: float, budget_s: float, device: torch.device, info: D.DistInfo) -> bool:
    """Whether the next iteration, expected to end ``end_s`` seconds after the start, would end past
    the time budget; under torchrun every rank follows rank 0's clock, so all ranks stop after the
    same iteration (their checkpoint shards stay consistent)."""
    out = end_s > budget_s
    if not info.enabled:
        return out
    import torch.distributed as dist

    flag = torch.tensor([float(out)], device=device)
    dist.broadcast(flag, src=0)
    return bool(flag.item())


def _to_cpu(obj: Any) -> Any:
    """A copy of nested dicts/lists/tuples with every tensor detached and moved to the CPU."""
    if isinstance(obj, Tensor):
        return obj.detach().cpu()
    if isinstance(obj, dict):
        return {k: _to_cpu(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return type(obj)(_to_cpu(v) for v in obj)
    return obj


def _rollout(env, forward, policy, storage, obs, cfg, generator, autocast, device, norm_reduce=None):
    """Collect ``cfg.rollout`` steps into ``storage``; returns the next obs and episode tallies.

    Every step's observation is merged into the policy's running input statistics (when it
    normalises) before the forward pass that acts on it; the stored observations are raw, so the
    PPO update standardises them with the statistics of the end of the rollout.

    The environment steps with value checks off (its finiteness check of the actions is a host
    sync per step); instead the actions' finiteness is AND-ed into a device flag,
    ``actions_finite``, which :func:`_check_rollout` reads once after the rollout."""
    n = cfg.num_envs
    # Tallies (tensors, no host sync): episodes ended, successes, falls, timeouts, return, length,
    # summed length of the episodes that timed out.
    tally = torch.zeros(7, device=device)
    difficulty = torch.zeros((), device=device)
    actions_finite = torch.ones((), dtype=torch.bool, device=device)
    # Per terrain family (environments that report info["family"]): env-steps, summed difficulty,
    # episodes ended, successes.
    by_family = torch.zeros(len(C.FAMILIES), 4, device=device)
    with torch.no_grad():
        for _ in range(cfg.rollout):
            with record_function("leap.policy_act"):
                policy.update_normalization(obs, norm_reduce)
                with autocast():
                    mean, value = forward(obs)
                mean = mean.float()
                actions = policy.sample(mean, generator)
                log_prob, _ = policy.log_prob_entropy(mean, actions)
                storage.add_action(obs, actions, log_prob, value.float())
            actions_finite &= torch.isfinite(actions).all()
            with record_function("leap.env_step"), finite_checks(False):
                obs, reward, terminated, truncated, info = env.step(actions)
            boot_idx = (truncated & ~terminated).nonzero()[:, 0]
            with autocast():
                final_values = _final_values(forward, info, boot_idx, n, device)
            storage.add_outcome(reward, terminated, truncated, final_values, gamma=cfg.gamma)
            done = (terminated | truncated).float()
            tally += torch.stack(
                [
                    done.sum(),
                    (info["success"].float() * done).sum(),
                    (info["fall"].float() * done).sum(),
                    (info["timeout"].float() * done).sum(),
                    (info["episode_return"].float() * done).sum(),
                    (info["episode_length"].float() * done).sum(),
                    (info["episode_length"].float() * info["timeout"].float() * done).sum(),
                ]
            )
            difficulty += info["difficulty"].float().mean()
            if "family" in info:
                success = info["success"].float() * done
                cols = torch.stack([torch.ones_like(done), info["difficulty"].float(), done, success], dim=1)
                by_family.index_add_(0, info["family"], cols)
    return obs, {
        "tally": tally,
        "difficulty": difficulty / cfg.rollout,
        "actions_finite": actions_finite,
        "by_family": by_family,
    }


def _episode_stats(episode: dict, info: D.DistInfo) -> dict[str, float]:
    """Episode metrics of one iteration, summed over ranks (rates are NaN if no episode ended)."""
    packed = torch.cat([episode["tally"], episode["difficulty"][None], episode["by_family"].flatten()])
    if info.enabled:
        packed = D.all_reduce_mean(packed, info)  # means of sums: ratios below are unaffected
    values = packed.tolist()
    ended, success, fall, timeout, ret, length, timeout_length, difficulty = values[:8]
    rate = (lambda x: x / ended) if ended > 0 else (lambda x: math.nan)
    families: dict[str, float] = {}
    for k, name in enumerate(C.FAMILIES):  # the families the environments played this iteration
        steps, d_sum, f_ended, f_success = values[8 + 4 * k : 12 + 4 * k]
        if steps > 0:
            families[f"family/{name}/difficulty"] = d_sum / steps
            families[f"family/{name}/success_rate"] = f_success / f_ended if f_ended > 0 else math.nan
    return families | {
        # Of the steps of the episodes that ended this iteration, the share spent in episodes that
        # timed out (an estimate of the samples spent on episodes that never finish).
        "timeout_step_share": timeout_length / length if length > 0 else math.nan,
        "episodes": ended * info.world_size,
        "success_rate": rate(success),
        "fall_rate": rate(fall),
        "timeout_rate": rate(timeout),
        "episode_return": rate(ret),
        "episode_length": rate(length),
        "difficulty": difficulty,
    }


def _check_rollout(
    storage: RolloutStorage, iteration: int, info: D.DistInfo, *, actions_finite: Tensor | None = None
) -> None:
    """Raise :class:`NonFiniteRolloutError` naming the first non-finite rollout quantity: the
    policy's actions first (``actions_finite``, the rollout's device flag; a non-finite action is the
    cause of whatever follows it), then rewards, values and returns.

    Collective: every rank learns whether any rank saw one (one all-reduce of a flag), so all ranks
    stop together instead of some waiting in the next all-reduce forever.
    """
    found = None
    if actions_finite is not None and not bool(actions_finite):  # the rollout's one read of it
        bad = (~torch.isfinite(storage.actions).all(dim=-1)).nonzero()
        where = f"first at step {int(bad[0, 0])}, env {int(bad[0, 1])}, " if len(bad) else ""
        found = (
            f"the policy produced non-finite actions (NaN/inf) in the rollout of iteration {iteration} "
            f"({where}rank {info.rank}); the environment was stepped with them, so its rewards and "
            "state from there on are not meaningful"
        )
    for name, x in (("reward", storage.rewards), ("value", storage.values), ("return", storage.returns)):
        if found is not None:
            break
        bad = ~torch.isfinite(x)
        if bool(bad.any()):
            t, e = (int(i) for i in bad.nonzero()[0])
            found = (
                f"non-finite {name} ({float(x[t, e])}) in the rollout of iteration {iteration} "
                f"(step {t}, env {e}, rank {info.rank}); rewards include the γ·V(final_obs) truncation bootstrap"
            )
            break
    if info.enabled:
        flag = torch.tensor([float(found is not None)], device=storage.device)
        if float(D.all_reduce_mean(flag, info)) > 0 and found is None:
            found = f"non-finite rollout data on another rank in iteration {iteration}"
    if found is not None:
        raise NonFiniteRolloutError(found)


def _init_weights(policy: ActorCritic, cfg: TrainConfig) -> int:
    """Load the policy weights of ``cfg.init_from`` (a policy file or a training checkpoint) into
    ``policy``; returns the environment steps those weights had been trained for (their own
    ``global_step`` plus whatever they were warm-started from), recorded as ``pretrained_steps``."""
    state = ckpt.load_checkpoint(cfg.init_from, map_location="cpu")
    if "policy" not in state or "variant" not in state:
        raise ckpt.CheckpointError(
            f"init_from={cfg.init_from!r} is not a leap-train checkpoint or policy file "
            "(it has no policy weights and variant)"
        )
    if state["variant"] != cfg.variant:
        raise ckpt.CheckpointError(
            f"init_from={cfg.init_from!r} holds a {state['variant']!r} policy, this run trains "
            f"{cfg.variant!r}: the variants' observations differ"
        )
    src_cfg = state.get("train_config")

    # The architecture must match; the initial log-std and its bounds do not matter (the loaded
    # weights hold the log-std, and this run's bounds apply from its first step).
    def arch(p):
        return replace(p, init_log_std=0.0, log_std_bounds=None)

    if isinstance(src_cfg, TrainConfig) and arch(src_cfg.policy) != arch(cfg.policy):
        raise ckpt.CheckpointError(
            f"init_from={cfg.init_from!r} has policy architecture {src_cfg.policy}, this run {cfg.policy}"
        )
    try:
        policy.load_state_dict(state["policy"])
    except RuntimeError as e:  # shapes or keys differ (e.g. a file without train_config)
        raise ckpt.CheckpointError(f"init_from={cfg.init_from!r} does not fit this policy: {e}") from None
    return int(state.get("pretrained_steps", 0)) + int(state.get("global_step", 0))


_RESUME_KEYS = (
    "iteration",
    "global_step",
    "world_size",
    "num_envs",
    "rollout",
    "variant",
    "policy",
    "ppo",
    "ranks",
)
"""What a ``leap-train`` training checkpoint holds (and a policy file or a leap-go2 file lacks)."""


def _check_compatible(state: dict, cfg: TrainConfig, info: D.DistInfo) -> None:
    if state.get("kind") == ckpt.POLICY_KIND:
        raise ckpt.CheckpointError(
            f"cannot resume from {cfg.resume!r}: it is a policy file (export_policy: weights and "
            "config only); resume from the training checkpoint it was exported from"
        )
    missing = [k for k in _RESUME_KEYS if k not in state]
    if missing:
        hint = " (a leap-go2 π_loco file?)" if "format" in state or "total_steps" in state else ""
        raise ckpt.CheckpointError(
            f"cannot resume from {cfg.resume!r}: it is not a leap-train training checkpoint{hint}; "
            f"it lacks {missing}"
        )
    for key, want in (
        ("world_size", info.world_size),
        ("num_envs", cfg.num_envs),
        ("rollout", cfg.rollout),
        ("variant", cfg.variant),
    ):
        if state[key] != want:
            raise ckpt.CheckpointError(
                f"cannot resume: the checkpoint has {key}={state[key]!r}, this run {key}={want!r}"
            )
    if not isinstance(state["ranks"], list | tuple) or len(state["ranks"]) != info.world_size:
        raise ckpt.CheckpointError(f"cannot resume from {cfg.resume!r}: its per-process state is malformed")


# -- command line -------------------------------------------------------------------------------
def parse_args(argv: Sequence[str] | None = None) -> TrainConfig:
    """Parse ``leap-train`` arguments: ``--preset {paper,fast,cpu}`` (default paper) and ``--variant``
    choose the preset's defaults, every :class:`TrainConfig` field can then be overridden."""
    import tyro

    from leap import cli_checks as cc

    argv = list(sys.argv[1:] if argv is None else argv)
    preset, rest = cc.report("leap-train", lambda: cc.flag_value(argv, "--preset", "paper"))
    variant, rest = cc.report("leap-train", lambda: cc.flag_value(rest, "--variant", "active"))
    if preset not in PRESETS:
        cc.fail("leap-train", f"--preset must be one of {', '.join(PRESETS)}; got {preset!r}")
    if variant not in VARIANTS:
        cc.fail("leap-train", f"--variant must be one of {', '.join(VARIANTS)}; got {variant!r}")
    default = PRESETS[preset](variant)
    cfg = tyro.cli(
        TrainConfig,
        default=default,
        args=rest,
        prog="leap-train",
        description=(
            f"Train the LEAP navigation policy with PPO (preset: {preset}).\n"
            "Choose the defaults with --preset {paper,fast,cpu} (default paper) and --variant "
            "{passive,sweep,active,gt}; every field below overrides the preset. --resume PATH "
            "continues the run in PATH's own directory unless --log-dir says otherwise."
        ),
    )
    if cfg.resume is not None:
        resume = Path(cfg.resume)
        if resume.is_dir():  # a run directory: its rolling checkpoint
            cfg = replace(cfg, resume=str(resume / CHECKPOINT_NAME))
        from leap.cli_checks import flag_given

        if not flag_given(rest, "--log-dir"):
            # The continued run belongs with the one it continues, not in the preset's default directory.
            cfg = replace(cfg, log_dir=str(Path(cfg.resume).parent))
    return cfg


def check_invocation(cfg: TrainConfig, argv: Sequence[str] | None = None) -> None:
    """Refuse (``leap.cli_checks.CLIError``, one line naming the flag and the fix) what cannot run here,
    before anything is built or written: an unknown or uninstalled ``--backend``, a
    ``--device`` this machine lacks (the paper preset's default CUDA included) and a ``--log-dir`` that
    cannot be created (under a regular file, not writable)."""
    from leap import cli_checks as cc

    cc.check_backend(cfg.backend)
    if str(cfg.device).split(":")[0] == "cuda" and not torch.cuda.is_available():
        if not cc.flag_given(argv, "--device"):  # the preset's default, not the user's choice
            preset = cc.flag_value(argv, "--preset", "paper")[0]
            raise cc.CLIError(
                f"the {preset} preset trains on CUDA (device {cfg.device!r}), which is not available here "
                f"(torch {torch.__version__}); pass --preset cpu, or --device cpu to train this preset on the CPU"
            )
    cc.check_device(cfg.device)
    if cfg.cuda_graphs:
        cc.check_cuda_graphs(cfg.device, [cc.check_backend(cfg.backend)])
    if cfg.resume is None or cc.flag_given(argv, "--log-dir"):
        # (A --resume without --log-dir continues in the checkpoint's directory: the checkpoint's own
        # checks, leap.learn.checkpoint's CheckpointError, speak for a path that is not one.)
        cc.check_output_dir(cfg.log_dir, flag="--log-dir")


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point ``leap-train``; returns the process exit status."""
    from leap.cli_checks import report
    from leap.terrain.solve import enable_solve_workers

    enable_solve_workers()
    cfg = parse_args(argv)
    report("leap-train", lambda: check_invocation(cfg, argv))
    info = D.init_distributed(cfg.device)
    try:
        if info.is_main:
            # Temporary files of checkpoint and log writes that a kill cut off (atomic_output's).
            names = (CHECKPOINT_NAME, COMPACT_CHECKPOINT_NAME, "metrics.jsonl", VALIDATION_LOG_NAME)
            for tmp in remove_stale_temps(cfg.log_dir, names):
                print(f"leap-train: removed {tmp}, left by a write that was cut off", file=sys.stderr)
        result = train(cfg, dist_info=info)
    except (NonFiniteLossError, NonFiniteRolloutError):
        return 2
    except ckpt.CheckpointError as e:  # --resume / --init-from: one line, nothing trained or written
        print(f"leap-train: error: {e}", file=sys.stderr)
        return 2
    finally:
        D.shutdown(info)
    if cfg.resume is not None and result.checkpoint is None and not result.stats:
        # train() returned at once: the resumed checkpoint is at the end of its budget.
        if info.is_main:
            print(
                f"leap-train: the run in {Path(cfg.resume).parent} is finished ({result.iteration} "
                f"iterations, {result.global_step} steps); nothing to do"
            )
        return 0
    if info.is_main:
        s = result.stats
        print(
            f"leap-train: {result.iteration} iterations, {result.global_step} steps; "
            f"success {s.get('success_rate', math.nan):.3f}, difficulty {s.get('difficulty', math.nan):.3f}; "
            f"checkpoint {result.checkpoint}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
