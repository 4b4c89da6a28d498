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
