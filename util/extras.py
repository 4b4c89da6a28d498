"""Optional parts of sigmascope and the extras that install them.

The core install runs ``sigmascope reproduce lehman2018``; MuJoCo, the viewer, rerun, the rig's
serial port, PNG export, Ray and TensorBoard event files come with extras named for what they
enable. Code that needs one calls ``require("mujoco")`` before importing it: a missing extra then
raises ``MissingExtraError``, whose one-line message names the exact ``pip install`` to run (the
command line prints it and exits 2), instead of a bare ``ModuleNotFoundError`` from deep inside.
"""

from __future__ import annotations

import importlib.util

# extra -> (the modules it provides, what it enables: for the message)
EXTRAS: dict[str, tuple[tuple[str, ...], str]] = {
    "mujoco": (("mujoco", "gymnasium"), "MuJoCo (the pendulum swing-up and humanoid tasks)"),
    # gymnasium alone, for its classic-control environments; its MuJoCo ones need [mujoco].
    "gym": (("gymnasium",), "gymnasium environments (gym:ENV_ID)"),
    # gymnax brings gymnasium along, but a gymnax: landscape steps gymnax's own JAX dynamics.
    "gymnax": (("gymnax",), "gymnax environments (gymnax:ENV_ID)"),
    "viewer": (("viser",), "the browser viewer"),
    "rerun": (("rerun",), "rerun recording"),
    "hardware": (("serial",), "the rig's serial port"),
    "png": (("kaleido",), "PNG export"),
    "ray": (("ray",), "the Ray backend"),
    # Optional even where it is used: `--log` writes CSV without it, and says once what it lacks.
    "tensorboard": (("tensorboardX",), "TensorBoard event files"),
}


class MissingExtraError(ImportError):
    """An optional part that is not installed; the message names the pip command that adds it."""

    def __init__(self, extra: str, modules: list[str]):
        self.extra, self.modules = extra, modules
        enables = EXTRAS[extra][1]
        super().__init__(f"{enables} needs the {extra} extra ({', '.join(modules)} not installed): "
                         f"pip install 'sigmascope[{extra}]'")


def missing(extra: str) -> list[str]:
    """The modules of ``extra`` that cannot be imported here (empty when it is installed)."""
    modules, _ = EXTRAS[extra]
    return [m for m in modules if importlib.util.find_spec(m) is None]


def require(extra: str) -> None:
    """Raise ``MissingExtraError`` unless every module of ``extra`` is importable."""
    absent = missing(extra)
    if absent:
        raise MissingExtraError(extra, absent)
