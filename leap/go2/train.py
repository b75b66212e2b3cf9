"""Training π_loco with PPO, resumable across short runs (atomic checkpoints) (§13).

``train(cfg)`` runs ``cfg.iterations`` PPO iterations (or until ``cfg.time_budget_s``), resuming from
``<out>/checkpoint.pt`` when it exists: policy, optimiser, learning rate, iteration and sample counters,
curriculum rows and RNG states. A checkpoint is written atomically (temp file + fsync + rename,
:func:`leap.learn.checkpoint.save_checkpoint`) every ``save_every`` iterations and at the end, so a run
killed at any moment loses at most ``save_every`` iterations. Every iteration appends one JSON line
to ``<out>/train_log.jsonl`` (steps, mean reward, episode reward terms, tracking error, fall rate).

Presets (:func:`preset`): ``smoke`` (4 envs, 1 iteration: CLI test), ``cpu`` (64 envs on the
2-core box, [256, 128, 64] MLPs), ``gpu`` (4096 envs on MuJoCo Warp on CUDA, ``device='warp:cuda:0'``,
rsl_rl's [512, 256, 128]).

PPO is navigation's (:class:`leap.learn.ppo.PPO` on a :class:`leap.learn.storage.RolloutStorage`) with
rsl_rl's hyper-parameters (:func:`loco_ppo`) and π_loco's MLP actor-critic (:mod:`leap.go2.policy`):
the same GAE, surrogate and value clipping, the same KL-adaptive learning-rate rule, the same
:class:`leap.learn.ppo.NonFiniteLossError`, and the same time-out rule: a time-out (episode length
reached, or the base left the map) is a truncation, bootstrapped as r_t ← r_t + γ·V(final critic
observation), the state the step reached before the reset; a fall terminates.

Environment: :class:`leap.go2.env.LocoEnv` on the simulator ``cfg.env.device`` names (CPU MuJoCo or
MuJoCo Warp). Observations, rewards and resets stay on the simulator's device and the rollout loop
makes no host round trip: tracking errors, falls and episode statistics accumulate on the device and
are read once per iteration, with the simulator's buffer-overflow check.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from leap._io import remove_stale_temps, truncate_jsonl
from leap.go2.env import ACTOR_OBS_DIM, CRITIC_OBS_DIM, EnvConfig, LocoEnv
from leap.go2.policy import ActorCritic, PolicyConfig
from leap.go2.terrain import KINDS, TerrainConfig
from leap.learn.checkpoint import CheckpointError, error_line, load_checkpoint, save_checkpoint
from leap.learn.ppo import PPO, PPOConfig
from leap.learn.storage import RolloutStorage

POLICY_FORMAT = "leap-go2-policy-v1"


LOG_PPO_KEYS = {
    "policy_loss": "surrogate",
    "value_loss": "value_loss",
    "entropy": "entropy",
    "kl": "approx_kl",
    "clip_fraction": "clip_fraction",
    "grad_norm": "grad_norm",
    "explained_variance": "explained_variance",
    "lr": "lr_end",
    "action_std": "action_std",
}
"""train_log.jsonl key → :meth:`leap.learn.ppo.PPO.update` statistic (``lr``: the actor's learning rate
after the update, where the adaptive schedule left it)."""


def loco_ppo(*, entropy_coef: float = 0.01, **overrides: Any) -> PPOConfig:
    """π_loco's PPO hyper-parameters: rsl_rl's defaults for legged robots (IsaacLab
    ``UnitreeGo2RoughPPORunnerCfg``) on the shared :class:`leap.learn.ppo.PPO`: γ = 0.99, λ = 0.95,
    clip 0.2, 5 epochs × 4 mini-batches, value loss coefficient 1.0 (clipped), Adam lr 1e−3 with the
    KL-adaptive schedule (target KL 0.01; it steers the actor only), grad-norm clip 1.0, and a constant
    entropy bonus ``entropy_coef`` (rsl_rl's 0.01). ``overrides`` replace other PPOConfig fields."""
    base = {
        "epochs": 5,
        "minibatches": 4,
        "gamma": 0.99,
        "lam": 0.95,
        "lr": 1e-3,
        "lr_schedule": "adaptive",
        "desired_kl": 0.01,
        "value_coef": 1.0,
        "clip": 0.2,
        "max_grad_norm": 1.0,
        "entropy_coef": entropy_coef,
        "entropy_coef_final": entropy_coef,
    }
    return PPOConfig(**(base | overrides))


_CHECKPOINT_KEYS = ("policy", "optimizer", "lr", "iteration", "total_steps", "wall_s", "levels", "torch_rng")
"""What a train-loco checkpoint holds (a resume reads them all)."""


@dataclass(frozen=True, kw_only=True)
class TrainConfig:
    """A training run."""

    env: EnvConfig = field(default_factory=EnvConfig)
    """Environment settings."""
    ppo: PPOConfig = field(default_factory=lambda: loco_ppo())
    """PPO hyper-parameters (:func:`loco_ppo`: rsl_rl's recipe)."""
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    """Network sizes and initial action std."""
    steps_per_env: int = 24
    """Rollout length per environment per iteration."""
    iterations: int = 1000
    """Total PPO iterations of the run (counting resumed ones)."""
    time_budget_s: float = math.inf
    """Start no new iteration once this much wall time has passed since this invocation started [s],
    setup and kernel compile included (as ``leap-train --time-budget-s``), then checkpoint and export:
    a slice ends within one iteration plus the final save of its budget."""
    out: str = "out/go2/loco"
    """Run directory: checkpoint.pt, train_log.jsonl, policy.pt."""
    save_every: int = 10
    """Checkpoint period [iterations]."""
    device: str = "cpu"
    """Torch device of the policy, the rollout buffers and the PPO update ('cpu', 'cuda', 'cuda:N'). The
    ``gpu`` preset puts them on CUDA next to the MuJoCo Warp simulator: on the CPU, one thread's update of
    a 4096 × 24 rollout took ≈ 15 s of an 18 s iteration (H100 run, docs/benchmarks.md)."""
    torch_threads: int = 1
    """torch.set_num_threads (1: on the shared 2-core box a second torch thread made the update 10× slower)."""
    seed: int = 0
    """torch seed (the env has its own in ``env.seed``)."""


def smoke(**overrides: Any) -> TrainConfig:
    """A one-iteration run of 4 envs × 8 steps with [32, 32] MLPs (tests, a quick look)."""
    cfg = TrainConfig(
        env=EnvConfig(num_envs=4, nthread=1, terrain=TerrainConfig(levels=2, patch=4.0)),
        ppo=loco_ppo(minibatches=2, epochs=1),
        policy=PolicyConfig(actor_hidden=(32, 32), critic_hidden=(32, 32)),
        steps_per_env=8,
        iterations=1,
        save_every=1,
        out="out/go2/smoke",
    )
    return dataclasses.replace(cfg, **overrides)


def cpu(**overrides: Any) -> TrainConfig:
    """64 envs on CPU MuJoCo (2 threads), [256, 128, 64] MLPs."""
    cfg = TrainConfig(
        env=EnvConfig(num_envs=64, nthread=2, episode_s=10.0),
        # Entropy bonus ¼ of rsl_rl's: with 3 k-sample batches the noisy policy gradient lost to the
        # (noise-free) entropy gradient and the action std rose 1.0 → 1.6 over 15 M samples (docs/go2.md).
        ppo=loco_ppo(entropy_coef=0.0025),
        policy=PolicyConfig(actor_hidden=(256, 128, 64), critic_hidden=(256, 128, 64)),
        iterations=100000,
        save_every=5,
        out="out/go2/loco",
    )
    return dataclasses.replace(cfg, **overrides)


def gpu(**overrides: Any) -> TrainConfig:
    """4096 worlds on MuJoCo Warp with PPO on the card (the shipped π_loco's preset)."""
    cfg = TrainConfig(
        env=EnvConfig(num_envs=4096, device="warp:cuda:0", terrain=TerrainConfig(levels=10)),
        # Entropy bonus ¼ of rsl_rl's here too: at 0.01 a CUDA run of 97 M samples saw the action
        # std rise 0.9 → 2.4 after 10 M samples and the mean step reward fall from its peak at 40 M
        # (docs/go2.md).
        ppo=loco_ppo(entropy_coef=0.0025),
        device="cuda",
        torch_threads=4,
        iterations=3000,
        save_every=50,
        out="out/go2/loco_gpu",
    )
    return dataclasses.replace(cfg, **overrides)


PRESETS = {"smoke": smoke, "cpu": cpu, "gpu": gpu}
"""Preset factories by name (``leap-go2 train-loco --preset NAME``)."""


def preset(name: Literal["smoke", "cpu", "gpu"], **overrides: Any) -> TrainConfig:
    """The config of the preset ``name`` (a key of :data:`PRESETS`); ``overrides`` replace top-level
    TrainConfig fields. ``ValueError`` listing the presets for an unknown name."""
    try:
        factory = PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}") from None
    return factory(**overrides)


def _append_jsonl(path: Path, record: dict[str, Any]) -> None:
    with open(path, "a") as f:
        f.write(json.dumps(record) + "\n")
        f.flush()


def policy_file_state(
    actor_state: dict[str, Any], *, actor_hidden: Sequence[int], action_scale: float, record: dict[str, Any]
) -> dict[str, Any]:
    """The content of a policy file: the actor's state dict (normaliser + MLP), its layout, the action
    scale and the training record (:func:`export_policy`; ``leap.go2.evaluate.load_policy`` also builds
    it from a training checkpoint)."""
    return {
        "format": POLICY_FORMAT,
        "obs_dim": ACTOR_OBS_DIM,
        "act_dim": 12,
        "hidden": list(actor_hidden),
        "action_scale": action_scale,
        "state_dict": {k: v.detach().cpu().clone() for k, v in actor_state.items()},
        "record": record,
    }


def export_policy(
    policy: ActorCritic, path: str | os.PathLike, *, config: TrainConfig, record: dict[str, Any]
) -> Path:
    """Write the deployable actor (normaliser + MLP, no critic/optimiser) with its training record, atomically."""
    return save_checkpoint(
        path,
        policy_file_state(
            policy.actor.state_dict(),
            actor_hidden=config.policy.actor_hidden,
            action_scale=config.env.action_scale,
            record=record,
        ),
    )


@contextlib.contextmanager
def _no_distribution_validation() -> Iterator[None]:
    """torch.distributions without argument validation (its checks call ``.all()``: a host sync per call)."""
    before = torch.distributions.Distribution._validate_args
    torch.distributions.Distribution.set_default_validate_args(False)
    try:
        yield
    finally:
        torch.distributions.Distribution.set_default_validate_args(before)


class RolloutStats:
    """Rollout statistics of :class:`LocoEnv`, summed on its device and read once (one sync)."""

    def __init__(self, device: torch.device) -> None:
        self.acc = torch.zeros(5, dtype=torch.float64, device=device)  # Σ|e_v|, Σ|e_ψ̇|, n_alive, falls, dones

    def add(self, base: dict[str, Any], cmd: Any, done: Any, info: dict[str, Any]) -> None:
        """One step: tracking errors of the envs still running (finished ones have a new command)."""
        alive = (~done).double()
        self.acc += torch.stack(
            [
                ((base["v_body"][:, 0] - cmd[:, 0]).abs().double() * alive).sum(),
                ((base["omega"][:, 2] - cmd[:, 1]).abs().double() * alive).sum(),
                alive.sum(),
                info["fall"].double().sum(),
                done.double().sum(),
            ]
        )

    def read(self, env: LocoEnv) -> tuple[float, float, int, int, dict[str, list[float]]]:
        """(mean |v error|, mean |ψ̇ error|, falls, dones, episode means) of the rollout; also checks the
        simulator's overflow bits (the same sync)."""
        env.sim.check_overflow()
        sv, sw, n_alive, n_fall, n_done = self.acc.tolist()
        err_v = sv / n_alive if n_alive else math.nan
        err_w = sw / n_alive if n_alive else math.nan
        return err_v, err_w, int(n_fall), int(n_done), {k: [v] for k, v in env.pop_episode_stats().items()}


def check_config(cfg: TrainConfig) -> None:
    """Refuse a config that cannot run on this machine (``ValueError`` naming the field), before
    anything is built or written: ``train`` calls it first, ``leap-go2 train-loco`` before that."""
    if torch.device(cfg.device).type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device={cfg.device!r} needs CUDA, which this torch build/machine lacks; use 'cpu'")
    if cfg.env.device.startswith("warp:cuda") and not torch.cuda.is_available():
        raise ValueError(f"env.device={cfg.env.device!r} (--sim) needs CUDA, which this machine lacks")


def train(cfg: TrainConfig, *, log: bool = True) -> dict[str, Any]:
    """Run (or resume) training; returns the last iteration's log record."""
    t_invocation = time.monotonic()
    check_config(cfg)
    torch.set_num_threads(cfg.torch_threads)
    device = torch.device(cfg.device)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    ckpt_path, log_path = out / "checkpoint.pt", out / "train_log.jsonl"
    # Temporary files of checkpoint, policy and log writes that a kill cut off (atomic_output's).
    for tmp in remove_stale_temps(out, ("checkpoint.pt", "policy.pt", "train_log.jsonl")):
        print(f"train-loco: removed {tmp}, left by a write that was cut off")
    # The checkpoint is read (and checked) before the environment is built: a bad file fails at once.
    state = load_checkpoint(ckpt_path, map_location=device) if ckpt_path.exists() else None
    if state is not None:
        missing = [k for k in _CHECKPOINT_KEYS if k not in state]
        if missing:
            raise CheckpointError(
                f"cannot resume from {str(ckpt_path)!r}: it is not a train-loco checkpoint (it lacks "
                f"{missing}); move it away or pick another --out"
            )
    env = LocoEnv(cfg.env)
    torch.manual_seed(cfg.seed)  # the policy's initial weights, then the rollout's action samples
    policy = ActorCritic(ACTOR_OBS_DIM, CRITIC_OBS_DIM, 12, cfg.policy).to(device)
    ppo = PPO(policy, cfg.ppo, num_iterations=max(cfg.iterations, 1))
    T, N = cfg.steps_per_env, cfg.env.num_envs
    storage = RolloutStorage(
        num_steps=T,
        num_envs=N,
        obs_shapes={"actor": (ACTOR_OBS_DIM,), "critic": (CRITIC_OBS_DIM,)},
        action_dim=12,
        device=device,
    )
    it, total_steps, wall = 0, 0, 0.0
    if state is not None:
        saved_kinds = bool(state.get("config", {}).get("env", {}).get("fixed_kinds", False))
        if saved_kinds != cfg.env.fixed_kinds:  # e.g. a checkpoint trained with mixed kinds
            print(
                f"train-loco: resuming a run trained with fixed_kinds={saved_kinds} under "
                f"fixed_kinds={cfg.env.fixed_kinds}: the curriculum rows now track "
                f"{'one kind per env' if cfg.env.fixed_kinds else 'all kinds'} (docs/go2.md)"
            )
        try:
            policy.load_state_dict(state["policy"])
            ppo.optimizer.load_state_dict(state["optimizer"])
        except (RuntimeError, ValueError, KeyError, TypeError) as e:
            raise CheckpointError(
                f"cannot resume from {str(ckpt_path)!r}: its policy does not fit this run "
                f"({error_line(e)}); pick another --out"
            ) from None
        ppo.adaptive_lr = float(state["lr"])
        it, total_steps, wall = state["iteration"], state["total_steps"], state["wall_s"]
        if len(state["levels"]) == cfg.env.num_envs:
            env.level = torch.as_tensor(np.asarray(state["levels"]), dtype=torch.int64, device=env.device)
        if state.get("env_rng") is not None:
            env.generator.set_state(state["env_rng"].cpu())
        env.reset_envs(torch.ones(cfg.env.num_envs, dtype=torch.bool, device=env.device))
        torch.set_rng_state(state["torch_rng"].cpu())
        if device.type == "cuda" and state.get("cuda_rng") is not None:
            torch.cuda.set_rng_state(state["cuda_rng"].cpu(), device)
        env.obs, env.critic_obs = env._observe()
    # A run killed between two checkpoints logged iterations that this run repeats: keep each once.
    dropped = truncate_jsonl(log_path, "iteration", it)
    if dropped:
        print(f"train-loco: dropped {dropped} lines of {log_path} past the checkpoint's iteration {it}")
    t_start = time.monotonic()
    record: dict[str, Any] = {}

    obs, cobs = env.obs.to(device), env.critic_obs.to(device)  # no copy when the env lives on `device`

    def checkpoint() -> None:
        save_checkpoint(
            ckpt_path,
            {
                "policy": policy.state_dict(),
                "optimizer": ppo.state_dict()["optimizer"],
                "lr": ppo.adaptive_lr,
                "iteration": it,
                "total_steps": total_steps,
                "wall_s": wall + time.monotonic() - t_start,
                "levels": env.level.cpu().numpy().copy(),
                "env_rng": env.generator.get_state(),
                "torch_rng": torch.get_rng_state(),
                "cuda_rng": torch.cuda.get_rng_state(device) if device.type == "cuda" else None,
                "config": dataclasses.asdict(cfg),
            },
        )

    while it < cfg.iterations and time.monotonic() - t_invocation < cfg.time_budget_s:
        t_iter = time.monotonic()
        stats_acc = RolloutStats(env.device)
        storage.clear()
        # No torch.distributions checks either (on a GPU they synchronise every step).
        with torch.no_grad(), _no_distribution_validation():
            value = policy.value(cobs)
            for _ in range(T):
                dist = policy.dist(obs)
                action = dist.sample()
                storage.add_action(
                    {"actor": obs, "critic": cobs}, action, dist.log_prob(action).sum(-1), value
                )
                nobs, ncobs, reward, done, info = env.step(action.to(env.device))
                next_value = policy.value(ncobs.to(device))
                # A time-out is a truncation: the storage adds γ·V(final critic obs), the state reached
                # before the reset (leap.learn.storage); a fall terminates. A step that reset no env
                # returns the next observation itself as the final one, whose value is next_value.
                final = info["final_critic_obs"]
                final_values = next_value if final is ncobs else policy.value(final.to(device))
                storage.add_outcome(
                    reward.to(device),
                    info["fall"].to(device),
                    info["time_out"].to(device),
                    final_values,
                    gamma=cfg.ppo.gamma,
                )
                # after a reset the command of reset envs is new; done envs are left out
                stats_acc.add(info["base"], env.command, done, info)
                obs, cobs, value = nobs.to(device), ncobs.to(device), next_value
            storage.compute_returns(value, gamma=cfg.ppo.gamma, lam=cfg.ppo.lam)
        err_v, err_w, falls, dones_n, ep_stats = stats_acc.read(env)  # on the device: one sync
        stats = ppo.update(storage, it)
        # Normaliser statistics are frozen during a rollout and its update (so the stored log-probabilities
        # match what the update recomputes: the first ratio is exactly 1), then folded in.
        policy.actor.norm.update(storage.obs["actor"].flatten(0, 1))
        policy.critic_norm.update(storage.obs["critic"].flatten(0, 1))
        it += 1
        total_steps += T * N
        record = {
            "iteration": it,
            "total_steps": total_steps,
            "wall_s": round(wall + time.monotonic() - t_start, 1),
            "iter_s": round(time.monotonic() - t_iter, 2),
            "mean_step_reward": float(storage.rewards.mean()),
            "track_err_v": err_v,
            "track_err_yaw_rate": err_w,
            "falls_per_step": falls / (T * N),
            "episodes_done": dones_n,
            **level_stats(env),
            **{k: round(stats[v], 5) for k, v in LOG_PPO_KEYS.items()},
            **{f"ep/{k}": round(float(np.mean(v)), 5) for k, v in ep_stats.items()},
        }
        if log:
            _append_jsonl(log_path, record)
        if it % cfg.save_every == 0:
            checkpoint()
    checkpoint()
    wall = wall + time.monotonic() - t_start
    export_policy(policy, out / "policy.pt", config=cfg, record=record)
    env.close()
    return record


def level_stats(env: LocoEnv) -> dict[str, float]:
    """The curriculum's state, from one host copy of the rows: ``mean_level`` over all envs, then
    ``level/<kind>``, the mean row of the envs now on each terrain kind (kinds that no env is on are
    left out; with ``EnvConfig.fixed_kinds`` this is the curriculum's state per kind)."""
    level = env.level.cpu().numpy().astype(np.float64)
    kind = env.kind.cpu().numpy()
    return {"mean_level": float(level.mean())} | {
        f"level/{k}": round(float(level[kind == i].mean()), 4)
        for i, k in enumerate(KINDS)
        if (kind == i).any()
    }


def training_summary(log_path: str | os.PathLike, *, last: int = 50) -> dict[str, Any]:
    """Summarise a ``train_log.jsonl``: :func:`summarize_records` of its lines."""
    lines = [json.loads(x) for x in Path(log_path).read_text().splitlines() if x.strip()]
    if not lines:
        raise ValueError(f"{str(log_path)!r} holds no training records")
    return summarize_records(lines, last=last)


def summarize_records(lines: list[dict[str, Any]], *, last: int = 50) -> dict[str, Any]:
    """Totals of a run's log records, and means over the first and the last ``last`` iterations.

    Returns:
        ``iterations``, ``total_steps``, ``wall_s`` and, for ``mean_step_reward``, ``track_err_v``,
        ``track_err_yaw_rate``, ``falls_per_step`` and ``mean_level``, ``first`` and ``last`` means.
    """
    if not lines:
        raise ValueError("lines must hold at least one training record")
    keys = ("mean_step_reward", "track_err_v", "track_err_yaw_rate", "falls_per_step", "mean_level")
    head, tail = lines[:last], lines[-last:]
    return {
        "iterations": lines[-1]["iteration"],
        "total_steps": lines[-1]["total_steps"],
        "wall_s": lines[-1]["wall_s"],
        "first": {k: float(np.mean([r[k] for r in head])) for k in keys},
        "last": {k: float(np.mean([r[k] for r in tail])) for k in keys},
        "window": last,
    }
