"""Batched Go2 physics: multi-threaded CPU MuJoCo (``mujoco.rollout``) and GPU MuJoCo Warp (§13).

Both simulators expose the same small interface to :class:`leap.go2.env.LocoEnv`:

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
(``nworld`` = N) on CUDA; it is imported lazily and never needed by the tests.
"""

from __future__ import annotations

import copy
from typing import Any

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

    def close(self) -> None:
        """Stop the thread pool."""
        self._rollout.close()


class WarpSim:
    """N Go2 worlds on the GPU with MuJoCo Warp (same MuJoCo model as the CPU evaluation).

    Domain randomisation of friction, mass and motor strength writes the batched model arrays
    (``geom_friction``, ``body_mass``, ``actuator_gainprm/biasprm/forcerange``, expanded to one row
    per world). Requires ``mujoco_warp`` and a CUDA device; not exercised by the CPU tests.

    Args:
        model: The compiled ``mujoco.MjModel``.
        num_envs: Number of worlds.
    """

    def __init__(self, model: Any, num_envs: int) -> None:
        import mujoco
        import warp as wp

        try:
            import mujoco_warp as mjw
        except ImportError:  # the copy vendored by mujoco-mjx
            from mujoco.mjx.third_party import mujoco_warp as mjw

        self._mjw, self._wp = mjw, wp
        self.base_model = model
        self.num_envs = num_envs
        d = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, d, 0)
        self.m = mjw.put_model(model)
        try:  # capacity: ≤ 64 contacts per world (total) and 256 constraint rows per world (pyramidal, condim 3: 4 rows a contact)
            self.d = mjw.put_data(model, d, nworld=num_envs, nconmax=64 * num_envs, njmax=256)
        except TypeError:  # releases that size buffers themselves
            self.d = mjw.put_data(model, d, nworld=num_envs)
        self._base = {
            "geom_friction": model.geom_friction.copy(),
            "body_mass": model.body_mass.copy(),
            "actuator_gainprm": model.actuator_gainprm.copy(),
            "actuator_biasprm": model.actuator_biasprm.copy(),
            "actuator_forcerange": model.actuator_forcerange.copy(),
        }
        # mujoco_warp model arrays carry a leading world axis (size 1 after put_model, indexed
        # world % size): expanding it to N gives every world its own friction, mass and gains.
        self._batched = {k: np.repeat(v[None], num_envs, axis=0) for k, v in self._base.items()}
        for k, v in self._batched.items():
            setattr(self.m, k, wp.array(v, dtype=getattr(self.m, k).dtype))

    @property
    def qpos(self) -> np.ndarray:
        return self.d.qpos.numpy()

    @property
    def qvel(self) -> np.ndarray:
        return self.d.qvel.numpy()

    def set_state(self, index: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        q, v = self.d.qpos.numpy(), self.d.qvel.numpy()
        q[index], v[index] = qpos, qvel
        self.d.qpos.assign(q)
        self.d.qvel.assign(v)

    def set_params(
        self, index: np.ndarray, *, friction: np.ndarray, mass_offset: np.ndarray, motor_strength: np.ndarray
    ) -> None:
        b, base = self._batched, self._base
        index = np.asarray(index, np.intp)
        b["geom_friction"][index, :, 0] = friction[:, None]
        b["body_mass"][index, 1] = base["body_mass"][1] + mass_offset
        b["actuator_gainprm"][index, :, 0] = base["actuator_gainprm"][None, :, 0] * motor_strength[:, None]
        b["actuator_biasprm"][index, :, 1:3] = (
            base["actuator_biasprm"][None, :, 1:3] * motor_strength[:, None, None]
        )
        b["actuator_forcerange"][index] = base["actuator_forcerange"][None] * motor_strength[:, None, None]
        for k, v in b.items():
            getattr(self.m, k).assign(v)

    def step(self, ctrl: np.ndarray, nstep: int) -> np.ndarray:
        self.d.ctrl.assign(np.asarray(ctrl, np.float32))
        out = []
        for _ in range(nstep):
            self._mjw.step(self.m, self.d)
            out.append(self.d.sensordata.numpy())
        return np.stack(out, axis=1).astype(np.float64)

    def close(self) -> None:
        pass
