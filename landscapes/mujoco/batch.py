"""Stepping many episodes of one MuJoCo model together, for tasks whose every episode has the
same model (the pendulum rig): the physics of all episodes in one call per control step, and
an actuation delay applied to a whole batch of commands."""

from __future__ import annotations

import numpy as np


class BatchedPhysics:
    """Every episode's full physics state (time, qpos, qvel) as one row of ``state``, all rows
    advanced one control step per call of MuJoCo's ``rollout`` (C, no Python per episode:
    about half the time of stepping one MjData per episode from Python). All episodes start
    from the model's initial state; ``state[:, qpos_column + j]`` is qpos[j], and
    ``state[:, qvel_column + j]`` qvel[j]."""

    def __init__(self, model, count: int):
        import mujoco
        from mujoco import rollout

        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self._model_per_episode = [model] * count
        self._scratch = mujoco.MjData(model)
        self.state = np.zeros((count, mujoco.mj_stateSize(model, spec)))
        mujoco.mj_getState(model, self._scratch, self.state[0], spec)
        self.state[:] = self.state[0]
        self.qpos_column = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_TIME)  # qpos follows time, then qvel
        self.qvel_column = self.qpos_column + model.nq
        self._stepped = np.zeros((count, 1, self.state.shape[1]))
        self._no_sensors = np.zeros((count, 1, model.nsensordata))
        self._control = np.zeros((count, 1, model.nu))
        self._rollout = rollout.rollout

    def step(self, control: np.ndarray) -> np.ndarray:
        """Advance every episode by one control step (the model's timestep) with ``control``
        (P, nu), each actuator's ctrl; returns ``state`` after it."""
        self._control[:, 0] = control
        self._rollout(self._model_per_episode, self._scratch, self.state, self._control, nstep=1, skip_checks=True,
                      state=self._stepped, sensordata=self._no_sensors)
        self.state[:] = self._stepped[:, 0]
        return self.state


class ActuationDelay:
    """A command acts ``delay`` control steps after it is given (a rig's actuation delay;
    before the first command arrives, zero acts)."""

    def __init__(self, delay: int, count: int):
        self.delay = delay
        self.pending = np.zeros((delay + 1, count))  # commands not yet applied, oldest first

    def apply(self, command: np.ndarray) -> np.ndarray:
        """What acts this step (P,), given this step's ``command`` (P,). With a delay the result
        is a view of ``pending``, valid until the next call (callers use it at once)."""
        if not self.delay:
            return command
        pending = self.pending
        pending[:-1], pending[-1] = pending[1:].copy(), command
        return pending[0]
