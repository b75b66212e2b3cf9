"""Evaluation of π_loco on CPU MuJoCo (§12): command tracking, falls, success over pits/planks/steps.

``evaluate`` runs the deterministic actor (the Gaussian's mean) in :class:`leap.go2.env.LocoEnv` on
CPU MuJoCo with domain randomisation off (friction 1, nominal mass and motor strength):

1. **Flat tracking.** On flat ground, for each twist command in :data:`TRACK_COMMANDS` (held for
   ``duration_s``), the mean absolute error of the forward speed |v_x − v| [m/s] and of the yaw rate
   |ω_z − ψ̇| [rad/s] after a 1 s transient, and the fraction of episodes that fall.
2. **Terrain courses.** On one patch of each kind (pits, planks, steps) at difficulty 0.5, spawned at
   the centre facing +x with the command (``speed``, 0): success = the base crosses x = +2.3 m (past
   the features, ~2.5 m of travel) within ``duration_s`` without a fall and — on pits and planks —
   without dropping into a pit (the base never more than 0.2 m below its start height). The steps
   course climbs (0.095 m risers, 0.30 m treads). Each course also reports the tracking errors
   on it; ``course_difficulties`` repeats the courses at other difficulties (``course_sweep``).

A fall is the paper's (§12): base tilt > 60° or base–ground contact force > 25 % of the body weight
(:func:`leap.go2.rules.is_fall`). Results go to ``<out>/eval.json``; the gait is drawn to
``<out>/gait.png`` — rendered frames when an offscreen OpenGL context exists (``MUJOCO_GL=egl``), else a
matplotlib strip of the simulated base and feet trajectories.
"""

from __future__ import annotations

import json
import os
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import torch

from leap._io import atomic_output, write_text_atomic
from leap.go2.env import EnvConfig, LocoEnv
from leap.go2.model import HeightField
from leap.go2.policy import Actor
from leap.go2.terrain import TerrainConfig, single_patch
from leap.go2.train import POLICY_FORMAT, policy_file_state
from leap.learn.checkpoint import CheckpointError, error_line, read_file

DEFAULT_POLICY = resources.files("leap.go2") / "data" / "pi_loco.pt"
"""The policy checked into the package."""
TRACK_COMMANDS = ((0.0, 0.0), (0.5, 0.0), (1.0, 0.0), (1.5, 0.0), (-0.3, 0.0), (0.5, 1.0), (0.0, 1.5))
"""Twist commands (v [m/s], ψ̇ [rad/s]) of the flat-tracking test."""
COURSES = ("pits", "planks", "steps")
COURSE_DIFFICULTY = 0.5
COURSE_GOAL_X = 2.3
"""Success line of the terrain courses [m] (patch centre at x = 0)."""
TRANSIENT_S = 1.0
"""Tracking errors are averaged after this start-up transient [s]."""
DROP_LIMIT = 0.2
"""On pits/planks, a base more than this below its start height [m] has dropped into the pit."""


def load_policy(path: str | os.PathLike | None = None) -> tuple[Actor, dict[str, Any]]:
    """Load a policy file written by :func:`leap.go2.train.export_policy`, or the actor of a
    ``train-loco`` training checkpoint (``<out>/checkpoint.pt``), read as if it had been exported.

    Returns:
        (actor in eval mode, the file's metadata incl. ``record``).
    """
    path = Path(path) if path is not None else Path(str(DEFAULT_POLICY))
    # Checksummed files are verified; every unreadable file is one CheckpointError (a ValueError).
    state = read_file(path, map_location="cpu", what="policy file")
    try:
        if isinstance(state, dict) and {"policy", "config", "iteration", "total_steps"} <= state.keys():
            state = _checkpoint_as_policy(state)
        if not isinstance(state, dict) or state.get("format") != POLICY_FORMAT:
            raise CheckpointError(
                f"{str(path)!r} is neither a {POLICY_FORMAT} file nor a train-loco checkpoint"
                + (
                    " (a leap-train navigation file? leap-go2 eval-nav --checkpoint reads those)"
                    if isinstance(state, dict) and "variant" in state
                    else ""
                )
            )
        actor = Actor(state["obs_dim"], state["act_dim"], tuple(state["hidden"]))
        actor.load_state_dict(state["state_dict"])
    except CheckpointError:
        raise
    except Exception as e:  # (a foreign or damaged file's content: one line, not a traceback)
        raise CheckpointError(
            f"policy file {str(path)!r} does not hold a usable π_loco actor: {error_line(e)}"
        ) from None
    actor.eval()
    return actor, state


def _checkpoint_as_policy(state: dict[str, Any]) -> dict[str, Any]:
    """The policy-file dictionary :func:`leap.go2.train.export_policy` would write for a checkpoint."""
    cfg = state["config"]  # dataclasses.asdict of the run's TrainConfig
    return policy_file_state(
        {k.removeprefix("actor."): v for k, v in state["policy"].items() if k.startswith("actor.")},
        # (the network sizes moved from the "ppo" to the "policy" section of the config)
        actor_hidden=cfg["policy" if "policy" in cfg else "ppo"]["actor_hidden"],
        action_scale=cfg["env"]["action_scale"],
        record={"iteration": state["iteration"], "total_steps": state["total_steps"]},
    )


def _eval_config(n: int, duration_s: float, seed: int) -> EnvConfig:
    return EnvConfig(
        num_envs=n,
        episode_s=duration_s + 1.0,
        command_resample_s=1e9,
        friction_range=(1.0, 1.0),
        mass_offset_range=(0.0, 0.0),
        motor_strength_range=(1.0, 1.0),
        curriculum=False,
        nthread=1,
        seed=seed,
        terrain=TerrainConfig(levels=1),
    )


def run_episodes(
    actor: Actor,
    field: HeightField,
    command: tuple[float, float],
    *,
    episodes: int,
    duration_s: float,
    spawn: tuple[float, float, float] = (0.0, 0.0, 0.0),
    seed: int = 0,
    record_states: bool = False,
) -> dict[str, Any]:
    """Roll out ``episodes`` parallel episodes of ``duration_s`` with a fixed command.

    An episode ends at its first fall or time-out (leaving the map counts as one); the environment
    respawns it, but nothing after its end is recorded.

    Returns:
        ``fell`` (E,) bool (a fall before the end), ``fall_step`` (E,) int (−1: none), ``v_err`` /
        ``w_err`` mean abs tracking errors of v_x and the body-frame ω_z [m/s], [rad/s] after the
        transient (until the end; NaN for an episode that ended within the transient), ``final_xy``
        (E, 2) [m] (the last position before the end or a fall; for an episode that left the map,
        where it left), ``min_dz`` (E,) the lowest base height relative to the start [m], and with
        ``record_states`` the base/feet trajectories of episode 0.
    """
    env = LocoEnv(_eval_config(episodes, duration_s, seed), terrain=field, fixed_command=command, spawn=spawn)
    steps = round(duration_s / env.dt)
    skip = round(TRANSIENT_S / env.dt)
    fell = np.zeros(episodes, bool)
    ended = np.zeros(episodes, bool)
    fall_step = np.full(episodes, -1)
    alive_pos = env.sim.qpos[:, :2].copy()
    v_err, w_err, count = np.zeros(episodes), np.zeros(episodes), np.zeros(episodes)
    z0 = env.sim.qpos[:, 2].copy()
    min_dz = np.zeros(episodes)
    traj: dict[str, list[np.ndarray]] = {"base": [], "feet": [], "qpos": [], "contact": []}
    obs = env.obs
    with torch.no_grad():
        for t in range(steps):
            obs, _, _, done_t, info_t = env.step(actor(obs))
            done = done_t.numpy()
            info = {k: info_t[k].numpy() for k in ("fall", "contact", "foot_pos")}
            b = {
                k: v.numpy() for k, v in info_t["base"].items()
            }  # the state this step reached, before any respawn
            running = ~ended
            new_fall = info["fall"] & running
            fall_step[new_fall] = t
            fell |= new_fall
            ok = running & ~info["fall"]
            alive_pos[ok] = b["pos"][ok, :2]
            min_dz[ok] = np.minimum(min_dz[ok], b["pos"][ok, 2] - z0[ok])
            if t >= skip:
                v_err += np.abs(b["v_body"][:, 0] - command[0]) * ok
                w_err += np.abs(b["omega"][:, 2] - command[1]) * ok
                count += ok
            if record_states and running[0]:
                traj["base"].append(b["pos"][0].copy())
                traj["feet"].append(info["foot_pos"][0].copy())
                traj["qpos"].append(env.sim.qpos[0].copy() if not done[0] else traj["qpos"][-1])
                traj["contact"].append(info["contact"][0].copy())
            ended |= done
    out: dict[str, Any] = {
        "fell": fell,
        "fall_step": fall_step,
        "final_xy": alive_pos,
        "min_dz": min_dz,
        "v_err": np.where(count > 0, v_err / np.maximum(count, 1), np.nan),
        "w_err": np.where(count > 0, w_err / np.maximum(count, 1), np.nan),
    }
    if record_states:
        out["traj"] = {k: np.array(v) for k, v in traj.items()}
        out["model"] = env.model
        out["dt"] = env.dt
    env.close()
    return out


def _mean(x: Any) -> float | None:
    """Mean of the finite values, None and NaN left out (None if none is left: strict JSON has no NaN)."""
    x = np.array([np.nan if v is None else v for v in x], np.float64)
    return float(np.nanmean(x)) if np.isfinite(x).any() else None


def gait_summary(traj: dict[str, np.ndarray], dt: float) -> dict[str, Any]:
    """Describe a recorded gait: is it a trot, a shuffle, or standing?

    Args:
        traj: ``contact`` (T, 4) bool, ``feet`` (T, 4, 3) [m], ``base`` (T, 3) [m] of one episode.
        dt: Control period [s].

    Returns:
        ``duty_factor`` per foot (fraction of time in contact), ``touchdowns_per_s`` per foot,
        ``trot_fraction`` (steps with diagonal pairs in phase and the pairs alternating),
        ``max_foot_lift_m`` per foot (highest foot centre above its lowest), ``distance_m`` travelled.
    """
    c = np.asarray(traj["contact"], bool)
    feet, base = np.asarray(traj["feet"]), np.asarray(traj["base"])
    touchdowns = np.sum(c[1:] & ~c[:-1], axis=0)
    trot = (c[:, 0] == c[:, 3]) & (c[:, 1] == c[:, 2]) & (c[:, 0] != c[:, 1])
    lift = feet[..., 2].max(axis=0) - feet[..., 2].min(axis=0)
    return {
        "duty_factor": c.mean(axis=0).round(3).tolist(),
        "touchdowns_per_s": (touchdowns / (len(c) * dt)).round(3).tolist(),
        "trot_fraction": float(trot.mean()),
        "max_foot_lift_m": lift.round(4).tolist(),
        "distance_m": float(np.linalg.norm(base[-1, :2] - base[0, :2])),
    }


def flat_field(size: float = 40.0, resolution: float = 0.1) -> HeightField:
    """A flat heightmap of side ``size`` [m] centred on the origin."""
    n = round(size / resolution)
    return HeightField(
        heights=np.zeros((n, n), np.float32), resolution=resolution, origin=(-size / 2, -size / 2)
    )


def draw_gait(result: dict[str, Any], path: Path, *, frames: int = 6) -> str:
    """Draw the gait of ``result["traj"]``: rendered frames (EGL/OSMesa) or a matplotlib trajectory strip.

    Returns:
        "rendered" or "trajectory-plot" (which one was drawn).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    traj, dt = result["traj"], result["dt"]
    n = len(traj["base"])
    picks = np.linspace(0, n - 1, frames).astype(int)
    try:
        import mujoco

        model = result["model"]
        renderer = mujoco.Renderer(model, 240, 320)
        data = mujoco.MjData(model)
        cam = mujoco.MjvCamera()
        cam.distance, cam.azimuth, cam.elevation = 1.4, 120.0, -20.0
        images = []
        for i in picks:
            data.qpos[:] = traj["qpos"][i]
            mujoco.mj_forward(model, data)
            cam.lookat[:] = data.qpos[:3]
            renderer.update_scene(data, camera=cam)
            images.append(renderer.render().copy())
        renderer.close()
        fig, axes = plt.subplots(1, frames, figsize=(2.6 * frames, 2.4))
        for ax, img, i in zip(axes, images, picks, strict=True):
            ax.imshow(img)
            ax.set_title(f"t = {i * dt:.2f} s", fontsize=8)
            ax.axis("off")
        kind = "rendered"
    except Exception:  # no OpenGL context: plot the simulated states instead
        fig, axes = plt.subplots(2, 1, figsize=(10, 4), sharex=True)
        base, feet, contact = traj["base"], traj["feet"], traj["contact"]
        axes[0].plot(base[:, 0], base[:, 1], "k-", label="base")
        for k, name in enumerate(("FL", "FR", "RL", "RR")):
            axes[0].plot(
                feet[contact[:, k], k, 0], feet[contact[:, k], k, 1], ".", ms=2, label=f"{name} stance"
            )
        axes[0].set_ylabel("y [m]")
        axes[0].legend(fontsize=6, ncol=5)
        for k, name in enumerate(("FL", "FR", "RL", "RR")):
            axes[1].plot(base[:, 0], feet[:, k, 2], lw=0.8, label=name)
        axes[1].set_xlabel("x [m]")
        axes[1].set_ylabel("foot z [m]")
        kind = "trajectory-plot"
    fig.tight_layout()
    with atomic_output(path, suffix=".tmp.png") as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)
    return kind


def check_eval_args(*, episodes: int, duration_s: float, course_difficulties: tuple[float, ...]) -> None:
    """Raise ``ValueError`` naming the first bad argument of :func:`evaluate` (before any work)."""
    if episodes < 1:
        raise ValueError(f"episodes must be ≥ 1, got {episodes}")
    if not duration_s > TRANSIENT_S:
        raise ValueError(f"duration_s must be > {TRANSIENT_S} s, got {duration_s}")
    if any(not 0.0 <= d <= 1.0 for d in course_difficulties):
        raise ValueError(f"course_difficulties must lie in [0, 1], got {course_difficulties}")


def evaluate(
    policy: str | os.PathLike | None = None,
    *,
    episodes: int = 4,
    duration_s: float = 8.0,
    out: str | os.PathLike = "out/go2/eval",
    speed: float = 0.8,
    seed: int = 0,
    render: bool = True,
    commands: tuple[tuple[float, float], ...] = TRACK_COMMANDS,
    courses: tuple[str, ...] = COURSES,
    course_difficulties: tuple[float, ...] = (),
) -> dict[str, Any]:
    """Run the evaluation (see the module docstring) and write ``<out>/eval.json``.

    Args:
        policy: Policy file (None: the packaged one).
        episodes: Episodes per command and per course (≥ 1).
        duration_s: Episode length [s] (> TRANSIENT_S).
        out: Output directory.
        speed: Forward command on the courses [m/s].
        seed: Seed of the spawn noise.
        render: Draw ``gait.png`` from the v = 1.0 m/s (or first) flat episode.
        commands: Flat-tracking commands.
        courses: Terrain kinds of the courses.
        course_difficulties: Also run every course at these difficulties in [0, 1] (``course_sweep``
            in the results: where between the training rows the policy stops crossing).

    Returns:
        The JSON-able results.
    """
    check_eval_args(episodes=episodes, duration_s=duration_s, course_difficulties=course_difficulties)
    actor, meta = load_policy(policy)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    flat = flat_field()
    tracking = []
    gait_cmd = (1.0, 0.0) if (1.0, 0.0) in commands else commands[0]
    gait_result = None
    for cmd in commands:
        r = run_episodes(
            actor,
            flat,
            cmd,
            episodes=episodes,
            duration_s=duration_s,
            seed=seed,
            record_states=render and cmd == gait_cmd,
        )
        if "traj" in r:
            gait_result = r
        tracking.append(
            {
                "command": list(cmd),
                "v_err": _mean(r["v_err"]),
                "yaw_rate_err": _mean(r["w_err"]),
                "fall_rate": float(r["fell"].mean()),
            }
        )

    def course(kind: str, difficulty: float) -> dict[str, float]:
        field = single_patch(kind, difficulty)
        r = run_episodes(actor, field, (speed, 0.0), episodes=episodes, duration_s=duration_s, seed=seed)
        success = (r["final_xy"][:, 0] >= COURSE_GOAL_X) & ~r["fell"]
        if kind in ("pits", "planks"):
            success &= r["min_dz"] > -DROP_LIMIT
        return {
            "success_rate": float(success.mean()),
            "fall_rate": float(r["fell"].mean()),
            "mean_progress_m": float(r["final_xy"][:, 0].mean()),
            "v_err": _mean(r["v_err"]),
            "yaw_rate_err": _mean(r["w_err"]),
        }

    course_results = {kind: course(kind, COURSE_DIFFICULTY) for kind in courses}
    sweep = [
        {"kind": kind, "difficulty": float(d), **course(kind, d)}
        for d in course_difficulties
        for kind in courses
    ]
    result: dict[str, Any] = {
        "policy": str(policy or DEFAULT_POLICY),
        "training_record": meta.get("record", {}),
        "episodes": episodes,
        "duration_s": duration_s,
        "flat_tracking": tracking,
        "mean_v_err": _mean([t["v_err"] for t in tracking]),
        "mean_yaw_rate_err": _mean([t["yaw_rate_err"] for t in tracking]),
        "flat_fall_rate": float(np.mean([t["fall_rate"] for t in tracking])),
        "courses": course_results,
        "course_speed": speed,
        "course_difficulty": COURSE_DIFFICULTY,
    }
    if sweep:
        result["course_sweep"] = sweep
    if gait_result is not None:
        result["gait"] = {"command": list(gait_cmd), **gait_summary(gait_result["traj"], gait_result["dt"])}
        result["gait_image"] = str(out / "gait.png")
        result["gait_image_kind"] = draw_gait(gait_result, out / "gait.png")
    write_text_atomic(out / "eval.json", json.dumps(result, indent=1))
    return result


__all__ = ["draw_gait", "evaluate", "flat_field", "gait_summary", "load_policy", "run_episodes"]


def _fmt(x: float | None, digits: int = 3) -> str:
    return "—" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def comparison_table(results: list[tuple[str, dict[str, Any]]]) -> str:
    """One Markdown row per evaluated policy (``leap-go2 compare-loco``): flat tracking, the spin and
    backward commands, flat falls, and course success per kind and difficulty.

    Args:
        results: ``(name, evaluate(...) result)`` pairs; the courses proper (difficulty
            ``COURSE_DIFFICULTY``) and any ``course_sweep`` rows are merged per kind.

    Returns:
        The table, with a legend line above it.
    """
    if not results:
        raise ValueError("results must hold at least one (name, result) pair")
    kinds: list[str] = []
    diffs: set[float] = set()
    success: list[dict[tuple[str, float], float]] = []
    for _, r in results:
        s = {(k, float(r["course_difficulty"])): v["success_rate"] for k, v in r["courses"].items()}
        s.update({(x["kind"], float(x["difficulty"])): x["success_rate"] for x in r.get("course_sweep", [])})
        success.append(s)
        for k, d in s:
            if k not in kinds:
                kinds.append(k)
            diffs.add(d)
    ds = sorted(diffs)
    head = [
        "policy",
        "samples",
        "flat \\|v_x − v\\| [m/s]",
        "flat \\|ω_z − ψ̇\\| [rad/s]",
        "spin (0, 1.5)",
        "back (−0.3, 0)",
    ]
    head += ["flat falls", "courses crossed"] + [f"{k} at {' / '.join(f'{d:g}' for d in ds)}" for k in kinds]
    lines = [
        "Success in % per course difficulty; spin = yaw-rate error at (0, 1.5), back = speed error at "
        "(−0.3, 0); courses crossed = entries with success ≥ 50 %.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for (name, r), s in zip(results, success, strict=True):
        flat = {tuple(t["command"]): t for t in r["flat_tracking"]}
        spin, back = flat.get((0.0, 1.5)), flat.get((-0.3, 0.0))
        steps = r.get("training_record", {}).get("total_steps")
        row = [
            name,
            "—" if steps is None else f"{steps / 1e6:.1f} M",
            _fmt(r["mean_v_err"]),
            _fmt(r["mean_yaw_rate_err"]),
            _fmt(None if spin is None else spin["yaw_rate_err"], 2),
            _fmt(None if back is None else back["v_err"], 2),
            f"{100 * r['flat_fall_rate']:.0f} %",
            f"{sum(v >= 0.5 for v in s.values())} of {len(s)}",
        ]
        row += [" / ".join("—" if (k, d) not in s else f"{100 * s[(k, d)]:.0f}" for d in ds) for k in kinds]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"
