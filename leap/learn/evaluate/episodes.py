"""The episode runner (SPEC §12): :class:`PinnedNavEnv` (one pinned tile per environment row),
the recorders (:class:`GazeHistogram`, :class:`EpisodeTrace`) and :func:`run_episodes`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from leap import constants as C
from leap.learn.env import NavEnv, TilePool
from leap.learn.env.config import EnvConfig
from leap.learn.evaluate.runs import Run

PAN_BINS = 34
"""Gaze histogram: pan bins over [−85°, 85°] (5° each)."""
TILT_BINS = 24
"""Gaze histogram: tilt bins over [−60°, 60°] (5° each)."""


# -- the environment with pinned tiles ------------------------------------------------------------
class PinnedNavEnv(NavEnv):
    """A :class:`NavEnv` whose environment row i always plays tile ``pinned[i]`` of the pool.

    Uses NavEnv's ``tile_assignment``; after every step :attr:`end_xy` and :attr:`end_phi` hold the
    body position and φ before that step's in-place resets (``info["final_xy"]``, ``["final_phi"]``).

    Args:
        cfg, pool, backend, device, seed: As for :class:`NavEnv` (``pool`` must be a TilePool).
        pinned: Tile index per environment row, shape (cfg.num_envs,), int64, in [0, T).
    """

    def __init__(
        self,
        cfg: EnvConfig,
        pool: TilePool,
        *,
        pinned: torch.Tensor,
        backend=None,
        device: str | torch.device = "cpu",
        seed: int = 0,
    ) -> None:
        pinned = torch.as_tensor(pinned, dtype=torch.int64, device=torch.device(device))
        if pinned.shape != (cfg.num_envs,):
            raise ValueError(f"pinned must have shape ({cfg.num_envs},), got {tuple(pinned.shape)}")
        if bool((pinned < 0).any()) or bool((pinned >= pool.num_tiles).any()):
            raise ValueError(f"pinned tile indices must lie in [0, {pool.num_tiles})")
        super().__init__(cfg, pool, backend=backend, device=device, seed=seed, tile_assignment=pinned)
        self.end_xy = self.xy.clone()
        self.end_phi = self.phi.clone()

    def step(self, actions: torch.Tensor):
        out = super().step(actions)
        self.end_xy, self.end_phi = out[4]["final_xy"], out[4]["final_phi"]
        return out


# -- recorders ------------------------------------------------------------------------------------
class GazeHistogram:
    """Dwell time of the camera direction (pan, tilt), accumulated per control step (§12, Fig. 6).

    Bins: PAN_BINS × TILT_BINS over pan ∈ [−85°, 85°], tilt ∈ [−60°, 60°] (the gimbal range, §6).
    Counts accumulate on the device of the angles :meth:`add` is given (no host copy per control
    step: on a GPU the episode loop stays asynchronous); :attr:`counts` reads them back.
    """

    def __init__(self) -> None:
        self._counts = np.zeros((TILT_BINS, PAN_BINS), np.int64)
        self._device: torch.Tensor | None = None  # flat (TILT_BINS·PAN_BINS,) int64 on the angles' device

    @classmethod
    def from_counts(cls, counts) -> GazeHistogram:
        """A histogram holding ``counts`` (TILT_BINS × PAN_BINS step counts, e.g. a results file's
        ``counts_tilt_by_pan``)."""
        h = cls()
        c = np.asarray(counts, np.int64)
        if c.shape != h._counts.shape:
            raise ValueError(f"counts must have shape {h._counts.shape}, got {c.shape}")
        h._counts = c.copy()
        return h

    @property
    def counts(self) -> np.ndarray:
        """Control steps spent per bin, shape (TILT_BINS, PAN_BINS), int64 (row = tilt, low to high)."""
        if self._device is not None:
            self._counts = self._counts + self._device.view(TILT_BINS, PAN_BINS).cpu().numpy()
            self._device = None
        return self._counts

    def add(self, pan: torch.Tensor, tilt: torch.Tensor) -> None:
        """Count one control step for each (pan, tilt) [rad], shapes (M,)."""
        p, t = pan.detach().double(), tilt.detach().double()
        ip = torch.floor((p + C.PAN_LIMIT) / (2 * C.PAN_LIMIT) * PAN_BINS).clamp(0, PAN_BINS - 1).long()
        it = torch.floor((t + C.TILT_LIMIT) / (2 * C.TILT_LIMIT) * TILT_BINS).clamp(0, TILT_BINS - 1).long()
        if self._device is None or self._device.device != p.device:
            _ = self.counts  # fold counts from another device into the host copy
            self._device = torch.zeros(TILT_BINS * PAN_BINS, dtype=torch.int64, device=p.device)
        self._device.index_add_(0, it * PAN_BINS + ip, torch.ones_like(ip))

    def merge(self, other: GazeHistogram) -> None:
        self._counts = self.counts + other.counts

    def density(self) -> np.ndarray:
        """Dwell-time fractions, shape (TILT_BINS, PAN_BINS), float64, summing to 1 (zeros if empty)."""
        counts = self.counts
        total = counts.sum()
        return counts / total if total else np.zeros(counts.shape)


@dataclass(kw_only=True)
class EpisodeTrace:
    """Per-step record of one episode (poses from the start to the step before the end)."""

    family: str
    layout: int
    episode: int
    tile: int
    """Index of the episode's tile in the pool it ran on."""
    xy: list = field(default_factory=list)
    """Body centre per step [m], each (2,)."""
    yaw: list = field(default_factory=list)
    z: list = field(default_factory=list)
    rot: list = field(default_factory=list)
    """Body-to-world rotation per step, each (3, 3)."""
    pan: list = field(default_factory=list)
    tilt: list = field(default_factory=list)
    bm_fine: list = field(default_factory=list)
    """Fine belief (μ̂ [m], n_c) per step, each (2, 32, 32) (only when maps are recorded)."""
    bm_coarse: list = field(default_factory=list)
    """Coarse belief (μ̂ [m], n_c) per step, each (2, 32, 32) (only when maps are recorded)."""
    marker_z: float = math.nan
    """Goal-marker centre height [m] of the episode (§7)."""
    end_xy: tuple[float, float] | None = None
    """Final body position [m] (where a fall happened)."""
    outcome: str = ""
    """'success', 'fall' or 'timeout'."""

    def arrays(self) -> dict[str, np.ndarray]:
        """The per-step lists as stacked arrays (T, ...)."""
        out = {k: np.asarray(getattr(self, k), np.float32) for k in ("xy", "yaw", "z", "pan", "tilt")}
        if self.rot:
            out["rot"] = np.asarray(self.rot, np.float32)
        return out


# -- the episode runner ---------------------------------------------------------------------------
def _outcome_name(success: bool, fall: bool, timeout: bool) -> str:
    return "success" if success else "fall" if fall else "timeout" if timeout else "unfinished"


def outcome_record(
    run: Run,
    info: dict[str, torch.Tensor],
    j: int,
    *,
    row: tuple[str, int, int],
    difficulty: float,
    dt: float,
    ended: bool,
    steps: int,
    spawn_xy: Sequence[float],
    end_xy: Sequence[float],
) -> dict:
    """The outcome dict of environment ``j`` when its episode finishes (keys in docs/evaluation.md).

    Shared by ``leap-eval`` and the full-body evaluation (``leap.go2.fullbody``).

    Args:
        run: The agent (its ``name`` and ``seed`` label the record).
        info: The ``info`` of the step that finished it (``success``, ``fall``, ``timeout``,
            ``out_of_tile``, ``episode_length``, ``episode_return``: (N,) tensors).
        j: Environment index in the batch.
        row: (family, layout seed, episode index).
        difficulty: Spawn distance d of the episode.
        dt: Control period [s] (``time_to_goal`` = episode length · dt).
        ended: False when the episode was cut by a step cap (recorded as a ``capped`` timeout).
        steps: Control steps run so far in the batch (the length of a capped episode).
        spawn_xy, end_xy: Spawn and final body positions [m].
    """
    s, f, t = (bool(info[k][j]) and ended for k in ("success", "fall", "timeout"))
    t = t or not ended
    fam, layout, ep = row
    length = int(info["episode_length"][j])
    return {
        "method": run.name,
        "seed": run.seed,
        "family": fam,
        "layout": layout,
        "episode": ep,
        "difficulty": float(difficulty),
        "outcome": _outcome_name(s, f, t),
        "success": s,
        "fall": f,
        "timeout": t,
        "out_of_tile": bool(info["out_of_tile"][j]) and f,
        "capped": not ended,
        "steps": length if ended else int(steps),
        "time_to_goal": round(length * dt, 6) if s else None,
        "episode_return": float(info["episode_return"][j]) if ended else None,
        "spawn_xy": [round(float(v), 6) for v in spawn_xy],
        "end_xy": [round(float(v), 6) for v in end_xy],
    }


def run_episodes(
    run: Run,
    pool: TilePool,
    rows: Sequence[tuple[str, int, int, int]],
    *,
    difficulty: float | Sequence[float],
    eval_seed: int,
    batch_size: int,
    device: str,
    max_steps: int | None = None,
    gaze: GazeHistogram | None = None,
    trace: Sequence[int] = (),
    trace_maps: Sequence[int] = (),
    on_batch: Callable[[int, int, int, int], None] | None = None,
) -> tuple[list[dict], dict[int, EpisodeTrace]]:
    """Run one episode per row to its end, in batches of environments.

    Args:
        run: The agent and its environment configuration.
        pool: Tile pool holding every tile the rows name.
        rows: (family, layout seed, episode index, pool tile index) per episode.
        difficulty: Spawn distance d ∈ [0, 1] of every episode, or one per row (rows of several
            distances then share batches, e.g. the whole robustness sweep in one); the curriculum
            is frozen.
        eval_seed: Base seed; batch b of this run uses SeedSequence([eval_seed, run.seed, b]).
        batch_size: Environments stepped at once (≥ 1).
        device: Torch device (the pool's; the pool's backend steps the environments).
        max_steps: Optional cap [control steps] for quick runs: episodes still running then are
            recorded as timeouts with ``capped = True``. None: the §5 budget alone.
        gaze: Histogram to add every control step's (pan, tilt) of running episodes to.
        trace: Row indices whose poses are recorded per step.
        trace_maps: Row indices (a subset of ``trace``) whose belief maps are recorded too.
        on_batch: Called after each batch of environments has finished as ``on_batch(batches done,
            batches, episodes done, episodes)`` (progress; it reads nothing from the device).

    Returns:
        ``(outcomes, traces)``: one dict per row (in row order; keys in docs/evaluation.md) and
        the :class:`EpisodeTrace` of each traced row.
    """
    if isinstance(difficulty, (int, float)):
        diffs = [float(difficulty)] * len(rows)
    else:
        diffs = [float(d) for d in difficulty]
        if len(diffs) != len(rows):
            raise ValueError(f"difficulty must be a float or one per row ({len(rows)}), got {len(diffs)}")
    bad = [d for d in diffs if not 0.0 <= d <= 1.0]
    if bad:
        raise ValueError(f"difficulty must be in [0, 1], got {bad[0]}")
    if int(batch_size) < 1:
        raise ValueError(f"batch_size must be ≥ 1, got {batch_size}")
    if max_steps is not None and int(max_steps) < 1:
        raise ValueError(f"max_steps must be ≥ 1 or None, got {max_steps}")
    outcomes: list[dict | None] = [None] * len(rows)
    traces: dict[int, EpisodeTrace] = {}
    trace, trace_maps = set(int(i) for i in trace), set(int(i) for i in trace_maps)
    n_batches = -(-len(rows) // int(batch_size))
    for b, lo in enumerate(range(0, len(rows), int(batch_size))):
        chunk = list(range(lo, min(lo + int(batch_size), len(rows))))
        n = len(chunk)
        seed = int(np.random.SeedSequence([int(eval_seed), int(run.seed) % 2**32, b]).generate_state(1)[0])
        cfg = replace(run.env, num_envs=n, initial_difficulty=diffs[chunk[0]], curriculum_step=0.0)
        pinned = torch.tensor([rows[i][3] for i in chunk], dtype=torch.int64)
        env = PinnedNavEnv(cfg, pool, pinned=pinned, device=device, seed=seed)
        # the spawns (and §5 time budgets) of reset() follow each row's d
        env.curriculum.load_state_dict({"difficulty": torch.tensor([diffs[i] for i in chunk]), "step": 0.0})
        ctrl = run.make_controller()
        if hasattr(ctrl, "seed_batch"):  # a stochastic controller's noise follows the batch (runs.py)
            ctrl.seed_batch(seed)
        local = {
            j: traces.setdefault(
                i, EpisodeTrace(family=rows[i][0], layout=rows[i][1], episode=rows[i][2], tile=rows[i][3])
            )
            for j, i in enumerate(chunk)
            if i in trace
        }
        done_rows = run_batch(
            run,
            env,
            ctrl,
            [rows[i][:3] for i in chunk],
            difficulty=[diffs[i] for i in chunk],
            max_steps=max_steps,
            gaze=gaze,
            traces=local,
            trace_maps={j for j, i in enumerate(chunk) if i in trace_maps},
        )
        for j, i in enumerate(chunk):
            outcomes[i] = done_rows[j]
        if on_batch is not None:
            on_batch(b + 1, n_batches, chunk[-1] + 1, len(rows))
    return [o for o in outcomes if o is not None], traces


def run_batch(
    run: Run,
    env: NavEnv,
    ctrl,
    rows: Sequence[tuple[str, int, int]],
    *,
    difficulty: Sequence[float],
    max_steps: int | None = None,
    gaze: GazeHistogram | None = None,
    traces: dict[int, EpisodeTrace] | None = None,
    trace_maps: set[int] | frozenset[int] = frozenset(),
    on_finish: Callable[[dict, int], None] | None = None,
    on_step: Callable[[NavEnv, torch.Tensor], None] | None = None,
) -> list[dict]:
    """The episode loop of one batch: reset ``env``, step it with ``ctrl`` until every row's episode
    has ended (or ``max_steps``), and record each episode's outcome as it finishes.

    Shared by :func:`run_episodes` (``leap-eval``) and the full-body evaluation (``leap.go2.fullbody``,
    whose environment has the Go2 as its body).

    Args:
        run: The agent (labels the records).
        env: The batch's environment, ``len(rows)`` rows, its spawns set up for ``reset()``; besides
            NavEnv's interface it has ``end_xy`` (N, 2), the body positions before the last step's
            in-place resets (:class:`PinnedNavEnv`, ``FullBodyNavEnv``).
        ctrl: The controller (``run.make_controller()``, seeded by the caller if it samples).
        rows: (family, layout seed, episode index) of each environment row.
        difficulty: Spawn distance d of each row.
        max_steps: Optional cap [control steps]: episodes still running then are recorded as timeouts
            with ``capped = True``.
        gaze: Histogram to add every control step's (pan, tilt) of running episodes to.
        traces: ``{row: EpisodeTrace}`` of the rows whose poses are recorded per step.
        trace_maps: Rows (of ``traces``) whose belief maps are recorded too.
        on_finish: Called as ``on_finish(outcome, row)`` when a row's episode finishes, before the
            next step (e.g. to add keys that only the environment knows then).
        on_step: Called as ``on_step(env, running)`` before every control step, the reset's
            included, with the (N,) bool mask of the rows whose episode is still running (e.g. to
            read the environment's state as the agent acts on it).

    Returns:
        One outcome dict per row (:func:`outcome_record`), in row order.
    """
    n = len(rows)
    traces = traces or {}
    outcomes: list[dict | None] = [None] * n
    obs = env.reset()
    running = torch.ones(n, dtype=torch.bool, device=env.device)
    ctrl.reset(env, running.clone())
    spawn = env.xy.clone()
    steps = 0
    while bool(running.any()):
        if gaze is not None:
            gaze.add(env.pan[running], env.tilt[running])
        if on_step is not None:
            on_step(env, running)
        for j, tr in traces.items():
            if bool(running[j]):
                _record_step(tr, env, obs, j, maps=j in trace_maps)
        actions = ctrl.act(env, obs)
        obs, _, _, _, info = env.step(actions)
        steps += 1
        done = info["done"] & running
        capped = max_steps is not None and steps >= int(max_steps)
        finish = running.clone() if capped else done
        for j in finish.nonzero()[:, 0].tolist():
            ended = bool(done[j])
            end_xy = (env.end_xy[j] if ended else env.xy[j]).tolist()
            outcomes[j] = outcome_record(
                run,
                info,
                j,
                row=tuple(rows[j]),
                difficulty=difficulty[j],
                dt=env.cfg.dt,
                ended=ended,
                steps=steps,
                spawn_xy=spawn[j].tolist(),
                end_xy=end_xy,
            )
            if on_finish is not None:
                on_finish(outcomes[j], j)
            if j in traces:
                traces[j].end_xy = tuple(end_xy)
                traces[j].outcome = outcomes[j]["outcome"]
        running &= ~finish
        ctrl.reset(env, info["done"])
    return [o for o in outcomes if o is not None]


def _record_step(tr: EpisodeTrace, env: NavEnv, obs: dict[str, torch.Tensor], j: int, *, maps: bool) -> None:
    if not tr.xy:
        tr.marker_z = float(env.marker_z[j])
    tr.xy.append(env.xy[j].tolist())
    tr.yaw.append(float(env.yaw[j]))
    tr.z.append(float(env.z[j]))
    tr.rot.append(env.rot[j].tolist())
    tr.pan.append(float(env.pan[j]))
    tr.tilt.append(float(env.tilt[j]))
    if maps:
        for key in ("bm_fine", "bm_coarse"):
            getattr(tr, key).append(obs[key][j, [0, 2]].detach().cpu().numpy().astype(np.float32))
