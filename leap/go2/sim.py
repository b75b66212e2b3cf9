"""Batched Go2 physics: multi-threaded CPU MuJoCo (``mujoco.rollout``) and GPU MuJoCo Warp (§13).

Both simulators expose the same small NumPy interface:

- ``qpos`` (N, 19) and ``qvel`` (N, 18) arrays of the current states (free joint first: world
  position, unit quaternion w-x-y-z, then the 12 joints; qvel: world linear velocity, *body* angular
  velocity, joint velocities — MuJoCo's free-joint convention);
- ``step(ctrl, nstep)`` → sensordata of every sub-step, (N, nstep, 45) (layout in
  :mod:`leap.go2.model`);
- ``set_state(index, qpos, qvel)`` to reset some environments;
- ``set_params(index, friction=, mass_offset=, motor_strength=)`` for per-environment domain
  randomisation.

:class:`CpuSim` keeps one ``MjModel`` per environment (so each env can have its own friction, mass
and motor strength) and advances all of them with one ``mujoco.rollout`` call per policy step on a
persistent pool of ``nthread`` threads. :class:`WarpSim` runs ``mujoco_warp`` with one batched model
(``nworld`` = N) on a Warp device: ``"cuda:0"`` for training, ``"cpu"`` for the tests on a CPU-only box
(same code; ``mujoco_warp`` and ``warp`` are imported lazily, only when a WarpSim is made).

Both also expose the torch interface :class:`leap.go2.env.LocoEnv` drives: ``torch_device``,
``torch["qpos"]`` / ``torch["qvel"]``, ``step_torch(ctrl, nstep)`` → (nstep, N, 45),
``set_state_where(mask, qpos, qvel)``, ``set_params_where(mask, …)`` and ``check_overflow()``. On
:class:`WarpSim` these are device tensors of float32 (no host synchronisation); on :class:`CpuSim`
CPU tensors of float64 sharing its NumPy state.
"""

from __future__ import annotations

import copy
import warnings
from typing import Any, Final

import numpy as np

from leap.go2.model import N_SENSORDATA


def _state_offsets(model: Any) -> tuple[int, int]:
    """Offsets of qpos and qvel inside a ``mjSTATE_FULLPHYSICS`` state vector."""
    import mujoco

    offset, found = 0, {}
    spec = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
    bit = 1
    while bit <= spec:
        if spec & bit:
            if bit in (int(mujoco.mjtState.mjSTATE_QPOS), int(mujoco.mjtState.mjSTATE_QVEL)):
                found[bit] = offset
            offset += mujoco.mj_stateSize(model, bit)
        bit <<= 1
    return found[int(mujoco.mjtState.mjSTATE_QPOS)], found[int(mujoco.mjtState.mjSTATE_QVEL)]


class CpuSim:
    """N independent Go2 worlds on CPU MuJoCo, stepped together by ``mujoco.rollout``.

    Args:
        model: The compiled model (copied once per environment).
        num_envs: N ≥ 1.
        nthread: Worker threads of the rollout pool (0: run on the calling thread).
    """

    def __init__(self, model: Any, num_envs: int, *, nthread: int = 2) -> None:
        import mujoco
        from mujoco import rollout

        if num_envs < 1:
            raise ValueError(f"num_envs must be ≥ 1, got {num_envs}")
        if nthread < 0:
            raise ValueError(f"nthread must be ≥ 0, got {nthread}")
        if model.nsensordata != N_SENSORDATA:
            raise ValueError(
                f"model must be the leap Go2 ({N_SENSORDATA} sensor values), got {model.nsensordata}"
            )
        self.base_model = model
        self.models = [copy.copy(model) for _ in range(num_envs)]
        self.num_envs = num_envs
        self._nthread = nthread
        self._datas = [mujoco.MjData(model) for _ in range(max(nthread, 1))]
        self._rollout = rollout.Rollout(nthread=nthread)
        self._spec = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
        self.nstate = mujoco.mj_stateSize(model, self._spec)
        self._qpos_at, self._qvel_at = _state_offsets(model)
        self.state = np.zeros((num_envs, self.nstate))
        d = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, d, 0)
        mujoco.mj_getState(model, d, self.state[0], self._spec)
        self.state[:] = self.state[0]
        self._base_mass = model.body_mass.copy()
        self._base_gain = model.actuator_gainprm.copy()
        self._base_bias = model.actuator_biasprm.copy()
        self._base_force = model.actuator_forcerange.copy()
        self._warm = None

    @property
    def nq(self) -> int:
        return self.base_model.nq

    @property
    def qpos(self) -> np.ndarray:
        """Current generalised positions, (N, 19), float64 (a view into the state)."""
        return self.state[:, self._qpos_at : self._qpos_at + self.base_model.nq]

    @property
    def qvel(self) -> np.ndarray:
        """Current generalised velocities, (N, 18), float64 (a view into the state)."""
        return self.state[:, self._qvel_at : self._qvel_at + self.base_model.nv]

    def set_state(self, index: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Overwrite the states of environments ``index`` (K,) with qpos (K, 19), qvel (K, 18); time → 0."""
        index = np.asarray(index, np.intp)
        self.state[index] = 0.0
        self.state[index, self._qpos_at : self._qpos_at + self.base_model.nq] = qpos
        self.state[index, self._qvel_at : self._qvel_at + self.base_model.nv] = qvel

    def set_params(
        self, index: np.ndarray, *, friction: np.ndarray, mass_offset: np.ndarray, motor_strength: np.ndarray
    ) -> None:
        """Domain randomisation of environments ``index`` (K,).

        Args:
            friction: Sliding friction of every geom, (K,) (the feet have contact priority, so a foot–terrain
                contact uses exactly this value).
            mass_offset: Mass added to the trunk [kg], (K,).
            motor_strength: Factor on the servo gains and torque limits, (K,).
        """
        for j, i in enumerate(np.asarray(index, np.intp)):
            m = self.models[i]
            m.geom_friction[:, 0] = friction[j]
            m.body_mass[1] = self._base_mass[1] + mass_offset[j]
            m.actuator_gainprm[:, 0] = self._base_gain[:, 0] * motor_strength[j]
            m.actuator_biasprm[:, 1:3] = self._base_bias[:, 1:3] * motor_strength[j]
            m.actuator_forcerange[:] = self._base_force * motor_strength[j]

    def step(self, ctrl: np.ndarray, nstep: int) -> np.ndarray:
        """Hold ``ctrl`` (N, 12) joint targets [rad] for ``nstep`` physics steps.

        Returns:
            Sensor data of every sub-step, (N, nstep, 45), float64.
        """
        ctrl = np.asarray(ctrl, np.float64)
        if ctrl.shape != (self.num_envs, self.base_model.nu):
            raise ValueError(
                f"ctrl must have shape ({self.num_envs}, {self.base_model.nu}), got {ctrl.shape}"
            )
        control = np.repeat(ctrl[:, None, :], nstep, axis=1)
        state, sensordata = self._rollout.rollout(
            self.models, self._datas, self.state, control, nstep=nstep, skip_checks=False
        )
        self.state = np.ascontiguousarray(state[:, -1])
        return sensordata

    # -- torch interface of :class:`leap.go2.env.LocoEnv` (CPU tensors sharing the float64 state) ---------
    @property
    def torch_device(self) -> Any:
        """The torch device of :attr:`torch` and :meth:`step_torch` (the CPU)."""
        import torch

        return torch.device("cpu")

    @property
    def torch(self) -> dict[str, Any]:
        """``qpos`` (N, 19) and ``qvel`` (N, 18) as float64 tensors sharing the current state's memory
        (the next :meth:`step` replaces the state: read them again after it)."""
        import torch

        return {"qpos": torch.from_numpy(self.qpos), "qvel": torch.from_numpy(self.qvel)}

    def step_torch(self, ctrl: Any, nstep: int) -> Any:
        """:meth:`step` with a tensor ``ctrl`` (N, 12) [rad]; sensor data of every sub-step as a float64
        tensor (nstep, N, 45) (the layout of :meth:`WarpSim.step_torch`)."""
        import torch

        return torch.from_numpy(self.step(ctrl.detach().cpu().numpy(), nstep)).transpose(0, 1)

    def set_state_where(self, mask: Any, qpos: Any, qvel: Any) -> None:
        """:meth:`set_state` of the environments where the bool tensor ``mask`` (N,) is set; ``qpos``
        (N, 19) and ``qvel`` (N, 18) tensors (rows of the others are ignored)."""
        index = mask.nonzero()[:, 0].numpy()
        if len(index):
            self.set_state(index, qpos[index].numpy(), qvel[index].numpy())

    def set_params_where(self, mask: Any, *, friction: Any, mass_offset: Any, motor_strength: Any) -> None:
        """:meth:`set_params` of the environments where ``mask`` (N,) is set, from (N,) tensors."""
        index = mask.nonzero()[:, 0].numpy()
        if len(index):
            self.set_params(
                index,
                friction=friction[index].numpy(),
                mass_offset=mass_offset[index].numpy(),
                motor_strength=motor_strength[index].numpy(),
            )

    def check_overflow(self) -> None:
        """Nothing to check: CPU MuJoCo allocates contacts and constraint rows as it needs them."""

    def close(self) -> None:
        """Stop the thread pool."""
        self._rollout.close()


WARP_NCONMAX: Final = 72
"""Contacts allocated per world for :class:`WarpSim` (``nconmax``; mujoco_warp pools ``nconmax · N``
over all worlds). The Go2 has 18 collision geoms and mujoco_warp keeps ≤ 4 contacts per geom pair,
so 72 is the worst case of one world; measured peaks on the training map: 33 (robot dropped on its
side onto the steps), 8–16 elsewhere (docs/go2.md, "GPU path")."""
WARP_NJMAX: Final = 320
"""Constraint rows allocated per world for :class:`WarpSim` (``njmax``, a hard per-world limit). Every
terrain contact has condim 3 (the terrain's and the feet's), i.e. 4 pyramidal rows: 72 · 4 + 12
joint limits = 300 in the worst case; measured peak 132."""
WARP_DR_FIELDS: Final = (
    "geom_friction",
    "body_mass",
    "actuator_gainprm",
    "actuator_biasprm",
    "actuator_forcerange",
)
"""Model fields that :class:`WarpSim` allocates with one row per world (domain randomisation)."""


class WarpSim:
    """N Go2 worlds in one batched MuJoCo Warp model, on a Warp device ("cpu" or "cuda:0": same code).

    Per-world domain randomisation: ``mujoco_warp.put_model(..., batch_sizes=...)`` allocates the
    fields of :data:`WARP_DR_FIELDS` with a leading world axis of size N (mujoco_warp's kernels read
    row ``worldid % rows``, so the default single row is shared and an N-row array is per world);
    :meth:`set_params` writes row ``i`` of environment ``i`` in place. Friction, mass and motor
    strength have exactly :class:`CpuSim`'s meaning (derived constants such as ``body_invweight0``
    stay at their nominal values in both simulators).

    State and outputs live on the device as float32 (Warp's ``float``); the NumPy interface of
    :class:`CpuSim` (float64) costs one upload of ``ctrl`` and one download of sensordata, qpos and
    qvel per policy step, never per physics sub-step (the sub-steps' sensordata are gathered on the
    device). :attr:`torch` exposes zero-copy views of the device arrays for a device-resident consumer
    (ordered with the physics when used on torch's default CUDA stream).

    Device-resident interface (:class:`leap.go2.env.LocoEnv`): :meth:`step_torch` (ctrl and
    sensordata as device tensors), :meth:`set_state_where` / :meth:`set_params_where` (masked writes
    from device tensors, same meaning as :meth:`set_state` / :meth:`set_params`) and
    :meth:`check_overflow` (buffer overflows are OR-ed into a device accumulator by ``step_torch``
    and raised by this once-per-iteration check): none of them but the check synchronises the host.

    Attributes:
        torch: Zero-copy torch views (``wp.to_torch``) of the device Data arrays ``qpos`` (N, 19),
            ``qvel`` (N, 18), ``act``, ``qacc_warmstart``, ``ctrl`` (N, 12), ``time`` (N,),
            ``sensordata`` (N, 45) (float32) and ``overflow`` (N,) (int32 OverflowType bits).
        m, d: The mujoco_warp Model and Data.

    Args:
        model: The compiled leap Go2 ``mujoco.MjModel`` (plane or hfield terrain).
        num_envs: Number of worlds N ≥ 1.
        device: Warp device, e.g. ``"cpu"`` or ``"cuda:0"``; None: Warp's default (CUDA if present).
        nconmax: Contacts allocated per world (pooled over the worlds).
        njmax: Constraint rows allocated per world (hard limit per world).
        graph: Record the ``nstep`` physics steps of a :meth:`step` once as a Warp graph (a CUDA graph
            on GPUs; Warp 1.19 also replays graphs on its CPU device) and replay it; False launches the
            kernels one by one. Same results (test); a failed capture warns and falls back.

    Raises:
        ValueError: Bad ``num_envs``/``nconmax``/``njmax``, a model that is not the leap Go2, or an
            unknown device.
    """

    def __init__(
        self,
        model: Any,
        num_envs: int,
        *,
        device: str | None = None,
        nconmax: int = WARP_NCONMAX,
        njmax: int = WARP_NJMAX,
        graph: bool = True,
    ) -> None:
        import mujoco
        import mujoco_warp as mjw
        import torch
        import warp as wp

        if num_envs < 1:
            raise ValueError(f"num_envs must be ≥ 1, got {num_envs}")
        if nconmax < 1 or njmax < 1:
            raise ValueError(f"nconmax and njmax must be ≥ 1, got {nconmax}, {njmax}")
        if model.nsensordata != N_SENSORDATA:
            raise ValueError(
                f"model must be the leap Go2 ({N_SENSORDATA} sensor values), got {model.nsensordata}"
            )
        if model.nhfield > 0 and (model.geom_margin > 0).any():
            warnings.warn(
                "WarpSim: this model has an hfield and geom margins > 0: mujoco_warp 4.0.0 computes "
                "sphere–hfield contact distances 3 × margin smaller than MuJoCo C (measured; plane "
                "contacts agree), so GPU and CPU dynamics on the terrain differ slightly; margins of 0 "
                "restore agreement (docs/go2.md, 'GPU path')",
                stacklevel=2,
            )
        wp.init()
        try:
            self.device = wp.get_device(device)
        except (RuntimeError, ValueError) as e:
            raise ValueError(
                f"device must be a Warp device such as 'cpu' or 'cuda:0', got {device!r}: {e}"
            ) from e
        self._mjw, self._wp = mjw, wp
        self.base_model = model
        self.num_envs = num_envs
        self.nconmax, self.njmax = nconmax, njmax
        self._tdev = torch.device(wp.device_to_torch(self.device))
        # On CUDA, Warp launches go to Warp's device stream, a *blocking* stream: it synchronises
        # implicitly with the legacy default stream that torch uses, so torch reads/writes of the views
        # below are ordered with the physics, and the stream can be graph-captured (the null stream can't).
        d = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, d, 0)
        with self._scope():
            self.m = mjw.put_model(model, batch_sizes={k: num_envs for k in WARP_DR_FIELDS})
            # The 8 solver / 8 line-search iterations of go2.xml are a deliberate budget (CPU MuJoCo
            # stops there silently too): keep Warp's buffer-overflow prints, drop the iteration ones.
            self.m.opt.warn_overflow = int(
                mjw.OverflowType.ALL & ~(mjw.OverflowType.ITERATIONS | mjw.OverflowType.LS_ITERATIONS)
            )
            self.d = mjw.put_data(model, d, nworld=num_envs, nconmax=nconmax, njmax=njmax)
        self.torch = {
            k: wp.to_torch(getattr(self.d, k))
            for k in ("qpos", "qvel", "act", "qacc_warmstart", "ctrl", "time", "sensordata", "overflow")
        }
        self._params = {k: wp.to_torch(getattr(self.m, k)) for k in WARP_DR_FIELDS}
        self._base = {k: v[0].clone() for k, v in self._params.items()}
        self._overflow_mask = int(
            mjw.OverflowType.NEFC
            | mjw.OverflowType.NJMAX_NNZ
            | mjw.OverflowType.BROADPHASE
            | mjw.OverflowType.NARROWPHASE
            | mjw.OverflowType.CCD
            | mjw.OverflowType.HFIELD
        )
        self._host: dict[str, np.ndarray] = {}
        self._overflow_acc = torch.zeros(num_envs, dtype=torch.int32, device=self._tdev)
        self._graph = graph
        self._out: dict[int, Any] = {}  # nstep → (nstep, N, 45) float32 device buffer
        self._out_torch: dict[int, Any] = {}  # nstep → zero-copy torch view of that buffer
        self._graphs: dict[int, Any] = {}  # nstep → captured graph (None: capture failed)

    def _scope(self) -> Any:
        """Context: this simulator's Warp device."""
        return self._wp.ScopedDevice(self.device)

    @property
    def nq(self) -> int:
        return self.base_model.nq

    def _download(self, name: str) -> np.ndarray:
        if name not in self._host:
            import torch

            a = self.torch[name].to("cpu", torch.float64).numpy()
            a.flags.writeable = False
            self._host[name] = a
        return self._host[name]

    @property
    def qpos(self) -> np.ndarray:
        """Current generalised positions, (N, 19), float64 (a read-only host copy, refreshed after each change)."""
        return self._download("qpos")

    @property
    def qvel(self) -> np.ndarray:
        """Current generalised velocities, (N, 18), float64 (a read-only host copy, refreshed after each change)."""
        return self._download("qvel")

    def _index(self, index: np.ndarray) -> Any:
        import torch

        index = np.asarray(index)
        if index.ndim != 1 or not np.issubdtype(index.dtype, np.integer):
            raise ValueError(
                f"index must be a 1-D integer array, got shape {index.shape} dtype {index.dtype}"
            )
        if index.size and (index.min() < 0 or index.max() >= self.num_envs):
            raise ValueError(f"index must lie in [0, {self.num_envs}), got {index.min()} … {index.max()}")
        return torch.as_tensor(index.astype(np.int64), device=self._tdev)

    def _values(self, name: str, x: np.ndarray, shape: tuple[int, ...]) -> Any:
        import torch

        x = np.asarray(x, np.float64)
        if x.shape != shape or not np.isfinite(x).all():
            raise ValueError(f"{name} must be a finite array of shape {shape}, got {x.shape}")
        return torch.as_tensor(x, dtype=torch.float32, device=self._tdev)

    def set_state(self, index: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Overwrite the states of environments ``index`` (K,) with qpos (K, 19), qvel (K, 18); time → 0.

        As :class:`CpuSim` (which zeroes the whole physics state first), activations and the solver
        warm start of those worlds are cleared too; the other worlds are untouched.
        """
        i = self._index(index)
        k = len(i)
        q = self._values("qpos", qpos, (k, self.base_model.nq))
        v = self._values("qvel", qvel, (k, self.base_model.nv))
        t = self.torch
        t["qpos"][i] = q
        t["qvel"][i] = v
        t["time"][i] = 0.0
        t["act"][i] = 0.0
        t["qacc_warmstart"][i] = 0.0
        self._host.clear()

    def set_params(
        self, index: np.ndarray, *, friction: np.ndarray, mass_offset: np.ndarray, motor_strength: np.ndarray
    ) -> None:
        """Domain randomisation of environments ``index`` (K,), written into their own model rows.

        Args:
            index: Environments, (K,) int.
            friction: Sliding friction of every geom, (K,) (as :meth:`CpuSim.set_params`).
            mass_offset: Mass added to the trunk [kg], (K,).
            motor_strength: Factor on the servo gains and torque limits, (K,).
        """
        i = self._index(index)
        k = len(i)
        f = self._values("friction", friction, (k,))
        mo = self._values("mass_offset", mass_offset, (k,))
        ms = self._values("motor_strength", motor_strength, (k,))
        p, base = self._params, self._base
        p["geom_friction"][i, :, 0] = f[:, None]
        p["body_mass"][i, 1] = base["body_mass"][1] + mo
        p["actuator_gainprm"][i, :, 0] = base["actuator_gainprm"][None, :, 0] * ms[:, None]
        p["actuator_biasprm"][i, :, 1:3] = base["actuator_biasprm"][None, :, 1:3] * ms[:, None, None]
        p["actuator_forcerange"][i] = base["actuator_forcerange"][None] * ms[:, None, None]

    def step(self, ctrl: np.ndarray, nstep: int) -> np.ndarray:
        """Hold ``ctrl`` (N, 12) joint targets [rad] for ``nstep`` physics steps.

        Returns:
            Sensor data of every sub-step, (N, nstep, 45), float64 (the values ``mj_step`` computes
            from the state before each sub-step, as ``mujoco.rollout`` records them).

        Raises:
            RuntimeError: A world overflowed its contact or constraint buffers (``nconmax``/``njmax``).
        """
        import torch

        if nstep < 1:
            raise ValueError(f"nstep must be ≥ 1, got {nstep}")
        n, nu = self.num_envs, self.base_model.nu
        c = self._values("ctrl", ctrl, (n, nu))
        t = self.torch
        t["ctrl"].copy_(c)
        out = self._launch(nstep)
        overflow = (t["overflow"] & self._overflow_mask).cpu().numpy()
        t["overflow"].zero_()
        if overflow.any():
            self._raise_overflow(overflow)
        return self._wp.to_torch(out).permute(1, 0, 2).to("cpu", torch.float64).numpy()

    def _launch(self, nstep: int) -> Any:
        """Run ``nstep`` physics steps from the current ``ctrl`` (graph replay when enabled), no sync.

        Returns:
            The (nstep, N, 45) float32 Warp buffer of this ``nstep`` (reused by the next call).
        """
        out = self._out.get(nstep)
        if out is None:
            out = self._out[nstep] = self._wp.empty(
                (nstep, self.num_envs, N_SENSORDATA), dtype=self._wp.float32, device=self.device
            )
        with self._scope():
            if not self._graph:
                self._advance(out)
            else:
                if nstep not in self._graphs:
                    self._graphs[nstep] = self._capture(out)
                if self._graphs[nstep] is None:
                    self._advance(out)
                else:
                    self._wp.capture_launch(self._graphs[nstep])
        self._host.clear()
        return out

    def _raise_overflow(self, overflow: np.ndarray) -> None:
        """Raise the buffer-overflow RuntimeError for the per-world OverflowType bits ``overflow`` (N,)."""
        worlds = np.flatnonzero(overflow)
        raise RuntimeError(
            f"mujoco_warp buffer overflow (OverflowType bits {int(overflow[worlds[0]])}) in worlds "
            f"{worlds[:8].tolist()}: raise WarpSim's nconmax (now {self.nconmax}) / njmax (now {self.njmax})"
        )

    # -- device-resident interface (torch tensors on the simulator's device; no host synchronisation) --
    @property
    def torch_device(self) -> Any:
        """The torch device of the simulator's arrays (``cuda:k`` or ``cpu``)."""
        return self._tdev

    def step_torch(self, ctrl: Any, nstep: int) -> Any:
        """Hold ``ctrl`` (N, 12) joint targets [rad] for ``nstep`` physics steps, all on the device.

        The device twin of :meth:`step`: no upload, no download, no host synchronisation. Buffer
        overflows are OR-ed into a device accumulator instead of raising here; call
        :meth:`check_overflow` (one synchronisation) once in a while, e.g. once per PPO iteration.
        ``ctrl`` is not checked for finiteness (that would synchronise).

        Args:
            ctrl: Joint targets [rad], tensor (N, 12) on :attr:`torch_device` (cast to float32).
            nstep: Physics steps ≥ 1.

        Returns:
            Sensor data of every sub-step, tensor (nstep, N, 45), float32, on the device: a view of an
            internal buffer that the next ``step_torch``/``step`` with the same ``nstep`` overwrites.
        """
        import torch

        if nstep < 1:
            raise ValueError(f"nstep must be ≥ 1, got {nstep}")
        shape = (self.num_envs, self.base_model.nu)
        if not isinstance(ctrl, torch.Tensor) or tuple(ctrl.shape) != shape:
            raise ValueError(
                f"ctrl must be a torch tensor of shape {shape}, got {getattr(ctrl, 'shape', ctrl)}"
            )
        if ctrl.device != self._tdev:
            raise ValueError(f"ctrl must be on {self._tdev}, got {ctrl.device}")
        t = self.torch
        t["ctrl"].copy_(ctrl)
        out = self._launch(nstep)
        self._overflow_acc.bitwise_or_(t["overflow"] & self._overflow_mask)
        t["overflow"].zero_()
        if nstep not in self._out_torch:
            self._out_torch[nstep] = self._wp.to_torch(out)
        return self._out_torch[nstep]

    def check_overflow(self) -> None:
        """Raise if any :meth:`step_torch` since the last check overflowed a buffer (one host sync).

        Raises:
            RuntimeError: As :meth:`step`, naming the worlds and nconmax/njmax; the accumulator is cleared.
        """
        overflow = self._overflow_acc.cpu().numpy().copy()  # (on a CPU device .numpy() shares memory)
        self._overflow_acc.zero_()
        if overflow.any():
            self._raise_overflow(overflow)

    def _mask(self, mask: Any) -> Any:
        import torch

        if (
            not isinstance(mask, torch.Tensor)
            or mask.dtype != torch.bool
            or tuple(mask.shape) != (self.num_envs,)
        ):
            raise ValueError(
                f"mask must be a bool tensor of shape ({self.num_envs},), got {getattr(mask, 'shape', mask)}"
            )
        if mask.device != self._tdev:
            raise ValueError(f"mask must be on {self._tdev}, got {mask.device}")
        return mask

    def _tensor(self, name: str, x: Any, shape: tuple[int, ...]) -> Any:
        import torch

        if not isinstance(x, torch.Tensor) or tuple(x.shape) != shape:
            raise ValueError(f"{name} must be a torch tensor of shape {shape}, got {getattr(x, 'shape', x)}")
        return x.to(self._tdev, torch.float32)

    def set_state_where(self, mask: Any, qpos: Any, qvel: Any) -> None:
        """Masked :meth:`set_state`: worlds with ``mask`` take ``qpos``/``qvel``; the others keep theirs.

        Same meaning as :meth:`set_state` for the selected worlds (time, activations and the solver warm
        start → 0), written with ``torch.where`` over all worlds (no data-dependent shapes, no sync).

        Args:
            mask: Worlds to reset, bool tensor (N,) on :attr:`torch_device`.
            qpos: New positions, tensor (N, 19) (rows of unselected worlds are ignored).
            qvel: New velocities, tensor (N, 18).
        """
        import torch

        m = self._mask(mask)
        q = self._tensor("qpos", qpos, (self.num_envs, self.base_model.nq))
        v = self._tensor("qvel", qvel, (self.num_envs, self.base_model.nv))
        t = self.torch
        t["qpos"].copy_(torch.where(m[:, None], q, t["qpos"]))
        t["qvel"].copy_(torch.where(m[:, None], v, t["qvel"]))
        t["time"].masked_fill_(m, 0.0)
        t["act"].masked_fill_(m.view(-1, *([1] * (t["act"].ndim - 1))), 0.0)
        t["qacc_warmstart"].masked_fill_(m[:, None], 0.0)
        self._host.clear()

    def set_params_where(self, mask: Any, *, friction: Any, mass_offset: Any, motor_strength: Any) -> None:
        """Masked :meth:`set_params`: worlds with ``mask`` take the new values (N,) tensors; others keep theirs.

        Args:
            mask: Worlds to randomise, bool tensor (N,) on :attr:`torch_device`.
            friction: Sliding friction of every geom, (N,).
            mass_offset: Mass added to the trunk [kg], (N,).
            motor_strength: Factor on the servo gains and torque limits, (N,).
        """
        import torch

        m = self._mask(mask)
        n = self.num_envs
        f = self._tensor("friction", friction, (n,))
        mo = self._tensor("mass_offset", mass_offset, (n,))
        ms = self._tensor("motor_strength", motor_strength, (n,))
        p, base = self._params, self._base
        fr = p["geom_friction"]
        fr[:, :, 0] = torch.where(m[:, None], f[:, None], fr[:, :, 0])
        bm = p["body_mass"]
        bm[:, 1] = torch.where(m, base["body_mass"][1] + mo, bm[:, 1])
        g = p["actuator_gainprm"]
        g[:, :, 0] = torch.where(m[:, None], base["actuator_gainprm"][None, :, 0] * ms[:, None], g[:, :, 0])
        b = p["actuator_biasprm"]
        b[:, :, 1:3] = torch.where(
            m[:, None, None], base["actuator_biasprm"][None, :, 1:3] * ms[:, None, None], b[:, :, 1:3]
        )
        fr_ = p["actuator_forcerange"]
        fr_.copy_(torch.where(m[:, None, None], base["actuator_forcerange"][None] * ms[:, None, None], fr_))

    def _advance(self, out: Any) -> None:
        """``out.shape[0]`` physics steps; sensordata of step k → ``out[k]`` (N, 45), all on the device."""
        for k in range(out.shape[0]):
            self._mjw.step(self.m, self.d)
            self._wp.copy(out[k], self.d.sensordata)

    def _capture(self, out: Any) -> Any:
        """Record :meth:`_advance` as a graph (nothing runs while recording); None if capture fails."""
        try:
            with self._wp.ScopedCapture() as capture:
                self._advance(out)
        except Exception as e:  # any capture failure: launch the kernels eagerly instead
            warnings.warn(
                f"WarpSim: graph capture failed ({e!r}); launching kernels one by one", stacklevel=3
            )
            return None
        return capture.graph

    def close(self) -> None:
        """Nothing to release (device arrays are freed with the object)."""
