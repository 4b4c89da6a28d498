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

    def __init__(self, model, count: int, models: list | None = None):
        """``models``: one per episode (each a copy of ``model`` with other numbers, the same
        structure: ``dynamics.apply``); by default every episode has ``model``."""
        import mujoco
        from mujoco import rollout

        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self._model_per_episode = list(models) if models is not None else [model] * count
        self._scratch = mujoco.MjData(model)
        self.state = np.zeros((count, mujoco.mj_stateSize(model, spec)))
        mujoco.mj_getState(model, self._scratch, self.state[0], spec)
        self.state[:] = self.state[0]
        self.qpos_column = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_TIME)  # qpos follows time, then qvel
        self.qvel_column = self.qpos_column + model.nq
        self._stepped = np.zeros((count, 1, self.state.shape[1]))
        self._no_sensors = np.zeros((count, 1, model.nsensordata))
        self._control = np.zeros((count, 1, model.nu))
        # With a push: the controls and every body's applied force and torque (MuJoCo's order).
        self._pushing_spec = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED
        self._pushed = np.zeros((count, 1, model.nu + 6 * model.nbody))
        self._rollout = rollout.rollout

    def step(self, control: np.ndarray, root_force: np.ndarray | None = None) -> np.ndarray:
        """Advance every episode by one control step (the model's timestep) with ``control``
        (P, nu), each actuator's ctrl, and ``root_force`` (P, 3), N, on body 1 at its centre
        of mass if given (a push); returns ``state`` after it."""
        if root_force is None:
            self._control[:, 0] = control
            self._rollout(self._model_per_episode, self._scratch, self.state, self._control, nstep=1,
                          skip_checks=True, state=self._stepped, sensordata=self._no_sensors)
        else:
            nu = self._control.shape[2]
            self._pushed[:, 0, :nu] = control
            self._pushed[:, 0, nu + 6:nu + 9] = root_force  # body 1's force; body 0 is the world
            self._rollout(self._model_per_episode, self._scratch, self.state, self._pushed,
                          control_spec=self._pushing_spec, nstep=1, skip_checks=True, state=self._stepped,
                          sensordata=self._no_sensors)
        self.state[:] = self._stepped[:, 0]
        return self.state


class ActuationDelay:
    """A command acts ``delay`` control steps after it is given (a rig's actuation delay;
    before the first command arrives, zero acts). ``delay`` is one for all episodes or one per
    episode (P,); commands are (P,) or (P, actions)."""

    def __init__(self, delay, count: int, actions: int | None = None):
        self.delays = np.broadcast_to(np.asarray(delay, dtype=np.int64), (count,))
        longest = int(self.delays.max(initial=0))
        # Commands not yet applied, oldest first: row -1 is this step's, row -1 - d that of d steps ago.
        self.pending = np.zeros((longest + 1, count) + (() if actions is None else (actions,)))
        self._rows, self._ages = np.arange(count), longest - self.delays

    def apply(self, command: np.ndarray) -> np.ndarray:
        """What acts this step, given this step's ``command`` (each episode's delayed command)."""
        if len(self.pending) == 1:
            return command
        pending = self.pending
        pending[:-1], pending[-1] = pending[1:].copy(), command
        return pending[self._ages, self._rows]
