"""What the resume tests of the command line share: a `sigmascope run` killed with SIGKILL once
seed 0's checkpoint has reached an iteration, and the command run to its end."""

import json
import signal
import subprocess
import sys
import time

import numpy as np


def sigmascope(*args, timeout):
    return subprocess.run([sys.executable, "-m", "sigmascope", *args], capture_output=True, text=True, check=False,
                          stdin=subprocess.DEVNULL, timeout=timeout)


def checkpoint_at_least(folder, iteration: int) -> bool:
    """Whether seed 0's checkpoint in ``folder`` has reached ``iteration``."""
    for path in folder.glob("*-seed0.ckpt.npz"):
        try:
            with np.load(path) as data:
                return json.loads(str(data["meta"]))["next"] >= iteration
        except (OSError, ValueError, KeyError, EOFError):
            return False  # being replaced
    return False  # not there yet


def killed_after(flags, out, iteration: int, patience: float = 180) -> tuple[bool, int]:
    """`sigmascope run FLAGS --out OUT`, killed with SIGKILL (no chance to clean up) as soon as
    seed 0's checkpoint has reached ``iteration``, or after ``patience`` seconds: (whether it
    had, the process's return code)."""
    process = subprocess.Popen([sys.executable, "-m", "sigmascope", "run", *flags, "--out", str(out)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + patience
        while time.monotonic() < deadline and not checkpoint_at_least(out / "checkpoints", iteration):
            assert process.poll() is None, "the run ended before it could be killed"
            time.sleep(0.05)
        reached = checkpoint_at_least(out / "checkpoints", iteration)
    finally:
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=30)
    return reached, process.returncode
