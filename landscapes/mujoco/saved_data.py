"""MjData of episodes stepped from Python, saved mid-episode as plain arrays and put back, so
that a policy-gradient run's checkpoint (``EpisodeSlots.snapshot``) continues its episodes to the
very numbers an uninterrupted run steps to.

MuJoCo's integration state (``mjSTATE_INTEGRATION``: time, qpos, qvel, act, the solver's warm
start, controls and applied forces) is what ``mj_step`` integrates from. But a task reads some
of MjData's computed fields before it steps (gymnasium's Humanoid and ours, the centre of mass
from ``xipos``; Ant, ``xpos``), and those hold what the last ``mj_step`` computed, from the
positions before its last substep: recomputing them from the restored state would give other
numbers. So the fields a task may read are kept too, as they were (``READ_FIELDS``).
"""

from __future__ import annotations

import numpy as np

# MjData's computed fields that a task may read between steps (positions, frames, velocities,
# forces and sensors of the last step), kept as they were.
READ_FIELDS = ("xpos", "xquat", "xmat", "xipos", "ximat", "geom_xpos", "geom_xmat", "site_xpos", "site_xmat",
               "subtree_com", "cinert", "cvel", "cacc", "cfrc_int", "cfrc_ext", "qfrc_actuator", "actuator_force",
               "qfrc_constraint", "qacc", "sensordata")


def saved(model, datas) -> dict[str, np.ndarray]:
    """The episodes of ``datas`` (each an MjData of ``model``'s structure) as arrays, one row per
    MjData: its integration state and its ``READ_FIELDS``."""
    import mujoco

    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.zeros((len(datas), mujoco.mj_stateSize(model, spec)))
    for row, data in zip(state, datas):
        mujoco.mj_getState(model, data, row, spec)
    return {"integration": state, **{name: np.stack([np.array(getattr(data, name)) for data in datas])
                                     for name in READ_FIELDS}}


def restore(models, datas, arrays: dict[str, np.ndarray]) -> None:
    """Put ``saved``'s ``arrays`` back into ``datas`` (``models``: each one's model), in place."""
    import mujoco

    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    for i, (model, data) in enumerate(zip(models, datas)):
        mujoco.mj_setState(model, data, np.asarray(arrays["integration"][i], float), spec)
        for name in READ_FIELDS:
            getattr(data, name)[...] = arrays[name][i]
