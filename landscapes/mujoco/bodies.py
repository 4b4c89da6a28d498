"""What a recorded MuJoCo episode hands to viewers (``Landscape.rollout``): the model, whose geoms
draw each body, and every body's pose after every step."""

from __future__ import annotations

import numpy as np


def body_names(model) -> list[str]:
    """Every body's name in index order (body 0 is MuJoCo's world)."""
    import mujoco

    return [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i) or f"body{i}" for i in range(model.nbody)]


def rollout(model, dt: float, xpos, xquat, reward) -> dict:
    """The rollout contract's dict; poses (T, B, ...) with row 0 the start, rewards (T - 1,)."""
    xpos, xquat, reward = np.asarray(xpos, float), np.asarray(xquat, float), np.asarray(reward, float)
    if xpos.shape[:2] != xquat.shape[:2] or len(reward) != len(xpos) - 1:
        raise ValueError(f"poses {xpos.shape} and {xquat.shape} do not fit {len(reward)} rewards")
    return {"model": model, "body_names": body_names(model), "dt": float(dt), "xpos": xpos, "xquat": xquat,
            "reward": reward}


class Recorder:
    """One episode's trajectory for viewers: qpos, xpos and xquat at the reset and after every
    env step, with each step's action and reward."""

    def __init__(self, data):
        self.frames = {"qpos": [data.qpos.copy()], "xpos": [data.xpos.copy()], "xquat": [data.xquat.copy()],
                       "action": [], "reward": []}

    def add(self, data, action: np.ndarray, reward) -> None:
        self.frames["qpos"].append(data.qpos.copy())
        self.frames["xpos"].append(data.xpos.copy())
        self.frames["xquat"].append(data.xquat.copy())
        self.frames["action"].append(action.copy())
        self.frames["reward"].append(reward)

    def arrays(self, dt: float) -> dict:
        """The frames as arrays (one row per frame), with ``dt``, the seconds per env step."""
        recording = {k: np.asarray(v) for k, v in self.frames.items()}
        recording["dt"] = dt
        return recording
