"""The core of ``NavEnv.step`` as one CUDA graph replay (``NavEnv(..., cuda_graphs=True)``).

:meth:`NavEnv._step_core` — squash, EMA, gimbal, body, φ, reward, timeouts, stall, history, render
and belief update of all N, observation and ``info`` — has static shapes and no host sync, so it is
captured once and replayed every step; the rest of the step (the read of the done indices and the
subset resets of the finished environments, whose size is data-dependent) stays eager. The
protocol (docs/environment.md "Step cost", "CUDA graphs"):

* **Warm-up.** The first :data:`GRAPH_WARMUP` steps run the core eagerly on a side stream
  (Warp kernel compilation and module loading, the per-device constant caches, allocator and
  library warm-up), as the PPO update's graphed minibatch step does (``leap.learn.ppo``).
* **State.** The environment's tensor state is discovered, not listed: every tensor attribute of
  the environment, of each object from ``leap`` it holds (actuation, sweep, curriculum, tile pool,
  camera rig) and of each such object in a dict it holds (the belief states), one level deep
  (:func:`state_tensors`). At capture the current tensors become the **buffers** the graph reads.
  The core rebinds many attributes (``self.xy = ...``); at the end of the captured region each
  attribute whose tensor changed is copied into its buffer (``buffer.copy_(new)``, inside the graph)
  and set back to the buffer, so after a replay every attribute is again its buffer, holding the
  new values.
* **Copy-in.** Before every replay each attribute whose tensor is not its buffer (the eager resets
  rebind many through ``torch.where``; ``load_state_dict`` replaces them) is copied into the buffer
  and set back to it. A changed layout (another shape, dtype or device, or a tensor attribute
  added or removed) drops the graph: the next steps warm up and capture again.
* **Inputs.** The actions are copied into a static buffer; the render's range noise is drawn, from
  the environment's sensor-noise generator and outside the graph, into a static buffer with the
  same call as the eager step (``CameraRig.range_noise(..., out=buffer)``), so the random stream
  is the eager one and no generator is registered with the graph.
* **Outputs.** The graph's outputs live in its private memory and are overwritten by the next
  replay: the step returns fresh clones (the same aliasing as the eager step: ``info["final_obs"]``
  is the observation dict, the truncation flags are ``info["timeout"]``).

Capturing does not execute the core: the step that captures replays once right after. The
"emulation" mode (:class:`StepGraph` with ``emulate=True``) runs the same protocol — warm-up, buffer
discovery, copy-in, copy-back, noise into the static buffer, output clones — with the core called
eagerly in place of the capture and the replays, so the state protocol is tested on a CPU.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import torch

from leap.api import Backend

if TYPE_CHECKING:
    from leap.learn.env.env import NavEnv

__all__ = ["GRAPH_WARMUP", "StepGraph", "check_graphable", "state_tensors"]

GRAPH_WARMUP = 3
"""Eager steps of the core before :class:`StepGraph` captures it (as ``leap.learn.ppo``'s)."""

StatePath = tuple[Any, ...]
"""Where a state tensor lives, from the environment: ``("xy",)`` is ``env.xy``, ``("actuation",
"u")`` is ``env.actuation.u``, ``("beliefs", "fine", "stats")`` is ``env.beliefs["fine"].stats``."""


def check_graphable(env: NavEnv, *, emulate: bool = False) -> None:
    """Raise ValueError (naming ``cuda_graphs``) if ``env``'s step core cannot be graphed: a backend
    that does not take torch tensors (its calls are host round trips) or whose kernels a torch graph
    cannot capture (:attr:`leap.api.Backend.cuda_graph_capturable`), a subclass that replaced the
    body (:meth:`NavEnv._advance_body`, e.g. the full-body Go2 in MuJoCo on the CPU), or — unless
    ``emulate`` — a device that is not CUDA."""
    from leap.learn.env.env import NavEnv

    if not env.backend.accepts_torch:
        raise ValueError(
            f"cuda_graphs needs a backend that takes torch tensors; {env.backend.name!r} works on "
            "NumPy arrays (a host round trip per call); use the warp backend or cuda_graphs=False"
        )
    if not env.backend.cuda_graph_capturable:
        raise ValueError(
            f"cuda_graphs needs a backend whose kernels a torch CUDA graph can capture "
            f"(Backend.cuda_graph_capturable: warp); {env.backend.name!r} is not one; "
            "use the warp backend or cuda_graphs=False"
        )
    if type(env)._advance_body is not NavEnv._advance_body:
        raise ValueError(
            f"cuda_graphs graphs NavEnv's own kinematic body; {type(env).__name__} replaces "
            "_advance_body, so its step must run eagerly (cuda_graphs=False)"
        )
    if not emulate and env.device.type != "cuda":
        raise ValueError(f"cuda_graphs needs a CUDA device, got {env.device}; pass cuda_graphs=False")


def _is_component(value: Any) -> bool:
    """An object of this package whose tensor attributes are environment state (one level down)."""
    return (
        hasattr(value, "__dict__")
        and type(value).__module__.startswith("leap.")
        and not isinstance(value, Backend | StepGraph | type)
    )


def _tensors_of(obj: Any, prefix: StatePath) -> Iterator[tuple[StatePath, torch.Tensor]]:
    for name, value in vars(obj).items():
        if isinstance(value, torch.Tensor):
            yield (*prefix, name), value


def state_tensors(env: NavEnv) -> dict[StatePath, torch.Tensor]:
    """Every tensor the environment holds as state, by path (:data:`StatePath`): its own tensor
    attributes, those of each ``leap`` object among its attributes, and those of each ``leap``
    object (or tensor) in a dict attribute — one level deep."""
    found: dict[StatePath, torch.Tensor] = {}
    for name, value in vars(env).items():
        if isinstance(value, torch.Tensor):
            found[(name,)] = value
        elif isinstance(value, dict):
            for key, item in value.items():
                if isinstance(item, torch.Tensor):
                    found[(name, key)] = item
                elif _is_component(item):
                    found.update(_tensors_of(item, (name, key)))
        elif _is_component(value):
            found.update(_tensors_of(value, (name,)))
    return found


def _owner(env: NavEnv, path: StatePath) -> Any:
    obj: Any = env
    for key in path[:-1]:
        obj = obj[key] if isinstance(obj, dict) else getattr(obj, key)
    return obj


def _get(env: NavEnv, path: StatePath) -> torch.Tensor:
    owner = _owner(env, path)
    return owner[path[-1]] if isinstance(owner, dict) else getattr(owner, path[-1])


def _set(env: NavEnv, path: StatePath, value: torch.Tensor) -> None:
    owner = _owner(env, path)
    if isinstance(owner, dict):
        owner[path[-1]] = value
    else:
        setattr(owner, path[-1], value)


def _same_layout(a: torch.Tensor, b: torch.Tensor) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and a.device == b.device


def path_name(env: NavEnv, path: StatePath) -> str:
    """A path as Python spells it: ``env.actuation.u``, ``env.beliefs['fine'].stats``."""
    out, obj = "env", env
    for key in path:
        if isinstance(obj, dict):
            out, obj = out + f"[{key!r}]", obj.get(key)
        else:
            out, obj = out + f".{key}", getattr(obj, str(key), None)
    return out


def fresh(out: Any, memo: dict[int, Any] | None = None) -> Any:
    """A copy of nested dicts/tuples with every tensor cloned; a tensor or dict reached twice is
    copied once (so the copy keeps the original's aliasing)."""
    memo = {} if memo is None else memo
    if id(out) in memo:
        return memo[id(out)]
    if isinstance(out, torch.Tensor):
        copy: Any = out.clone()
    elif isinstance(out, dict):
        copy = {}
        memo[id(out)] = copy
        for k, v in out.items():
            copy[k] = fresh(v, memo)
        return copy
    elif isinstance(out, tuple):
        copy = tuple(fresh(v, memo) for v in out)
    else:
        copy = out
    memo[id(out)] = copy
    return copy


class StepGraph:
    """The graphed core of one :class:`NavEnv`'s step (module docstring).

    Args:
        env: The environment (:func:`check_graphable`).
        emulate: Run the protocol with the core called eagerly instead of captured and replayed
            (any device; for tests of the state protocol on a CPU).

    Attributes:
        buffers: The state tensors the graph reads and writes, by path (empty until captured).
        captures: How many times the core was captured (a changed layout captures anew).
    """

    def __init__(self, env: NavEnv, *, emulate: bool = False) -> None:
        check_graphable(env, emulate=emulate)
        self.env, self.emulate = env, emulate
        self.buffers: dict[StatePath, torch.Tensor] = {}
        self.captures = 0
        self._warm = 0
        self._captured = False
        self._graph: torch.cuda.CUDAGraph | None = None
        self._actions: torch.Tensor | None = None
        self._noise: torch.Tensor | None = None
        self._outputs: Any = None
        self._side = None if emulate else torch.cuda.Stream(device=env.device)

    @property
    def captured(self) -> bool:
        """Whether the core is captured (the next step replays it)."""
        return self._captured

    def core(self, actions: torch.Tensor):
        """``NavEnv._step_core`` of this step, through the graph: ``(obs, reward, terminated,
        truncated, info)`` before the resets, as fresh tensors."""
        if self._captured and not self._bind():
            self.drop()
        if not self._captured:
            if self._warm < GRAPH_WARMUP:
                self._warm += 1
                return self._warm_step(actions)
            self._capture(actions)
        self._actions.copy_(actions)
        self.env.rig.range_noise(self.env.num_envs, self.env._noise_rng, out=self._noise)
        if self.emulate:
            self._outputs = self._run_core()
        else:
            self._graph.replay()
        return fresh(self._outputs)

    def drop(self) -> None:
        """Forget the graph and its buffers; the next steps warm up and capture again."""
        self._graph, self._outputs, self._actions, self._noise = None, None, None, None
        self.buffers = {}
        self._captured, self._warm = False, 0

    # -- protocol ---------------------------------------------------------------------------------
    def _warm_step(self, actions: torch.Tensor):
        env = self.env
        noise = env._range_noise()
        if self._side is None:
            return env._step_core(actions, noise)
        current = torch.cuda.current_stream(env.device)
        self._side.wait_stream(current)
        with torch.cuda.device(env.device), torch.cuda.stream(self._side):
            out = env._step_core(actions, noise)
        current.wait_stream(self._side)
        return out

    def _capture(self, actions: torch.Tensor) -> None:
        """Take the current state tensors as the buffers and capture the core on static inputs (or,
        emulating, just take the buffers)."""
        env = self.env
        buffers: dict[StatePath, torch.Tensor] = {}
        storages: set[tuple[torch.device, int]] = set()
        for path, t in state_tensors(env).items():
            key = (t.device, t.untyped_storage().data_ptr())
            if key in storages and t.numel():  # shares memory with another buffer: own it
                t = t.clone()
                _set(env, path, t)
            storages.add(key)
            buffers[path] = t
        self.buffers = buffers
        self._actions = actions.clone()
        # Allocated, not drawn: the noise of every replay is drawn into it just before the replay.
        self._noise = torch.empty((env.num_envs, env.rig.num_rays), dtype=torch.float32, device=env.device)
        if not self.emulate:
            try:
                with torch.cuda.device(env.device):  # the capture stream is made on the current device
                    graph = torch.cuda.CUDAGraph()
                    with torch.cuda.graph(graph):
                        self._outputs = self._run_core()
            except Exception as e:
                # Nothing ran: the buffers still hold the state before this step; rebind to them.
                for path, buf in buffers.items():
                    _set(env, path, buf)
                self.drop()
                raise RuntimeError(
                    f"capturing NavEnv's step core in a CUDA graph failed ({type(e).__name__}: {e}); "
                    "cuda_graphs=False steps eagerly"
                ) from e
            self._graph = graph
            self._check_bound("after")
        self._captured = True
        self.captures += 1

    def _run_core(self):
        """The core on the static inputs, then every rebound attribute copied into its buffer and
        set back to it (captured with the core). Emulating, it also checks that every state
        attribute is its buffer before and after (what a graph reads and writes)."""
        if self.emulate:
            self._check_bound("before")
        out = self.env._step_core(self._actions, self._noise)
        for path, buf in self.buffers.items():
            cur = _get(self.env, path)
            if cur is buf:
                continue
            if not _same_layout(cur, buf):
                raise RuntimeError(
                    f"NavEnv._step_core changed {path_name(self.env, path)} from {buf.dtype} {tuple(buf.shape)} "
                    f"to {cur.dtype} {tuple(cur.shape)}: the core must keep the state's layout"
                )
            buf.copy_(cur)
            _set(self.env, path, buf)
        if self.emulate:
            self._check_bound("after")
        return out

    def _check_bound(self, when: str) -> None:
        """Every state tensor is its buffer ``when`` ("before"/"after") the core and its copy-back,
        and no tensor attribute appeared or went (one the graph would not know)."""
        now = state_tensors(self.env)
        if now.keys() != self.buffers.keys():
            new = sorted(path_name(self.env, p) for p in now.keys() - self.buffers.keys())
            gone = sorted(path_name(self.env, p) for p in self.buffers.keys() - now.keys())
            raise RuntimeError(f"{when} NavEnv._step_core: added tensor state {new}, removed {gone}")
        loose = [path_name(self.env, p) for p, t in now.items() if t is not self.buffers[p]]
        if loose:
            raise RuntimeError(f"state tensors {loose} are not their graph buffers {when} the core")

    def _bind(self) -> bool:
        """Copy-in: point every state attribute at its buffer, copying a rebound tensor's values in.
        False if the layout changed (the graph must be captured anew)."""
        env = self.env
        now = state_tensors(env)
        if now.keys() != self.buffers.keys():
            return False
        for path, cur in now.items():
            buf = self.buffers[path]
            if cur is buf:
                continue
            if not _same_layout(cur, buf):
                return False
            buf.copy_(cur)
            _set(env, path, buf)
        return True
