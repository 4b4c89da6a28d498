"""``sigmascope hardware check``: what a rig says it is, whether its sensors look sane at rest,
and the round-trip latency of the line (PING to PONG).

The session's journal (``hardware.journal``) goes to a folder of its own in the temporary
directory. A check that passes removes it. A check that fails keeps it and names it, since the
journal is what shows what went wrong: sensors that are not sane (the result's ``journal``), or
a ``RigError`` once the rig had sent something (the error's message). A check that never heard
from the rig (a port that does not open, a silent line) has nothing to show and removes it too.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from sigmascope.hardware.driver import Journal, Rig, RigError

REST_VELOCITY = 2000  # counts/s: faster than this, the arm is not at rest (or the encoder is broken)
REST_CURRENT_MA = 100  # disarmed, the current sensor should read about zero


def check(port: str, pings: int = 200) -> dict:
    """INFO, one STATE disarmed, and ``pings`` timed round trips; ``journal`` is the folder of
    the session's journal when the sensors are not sane, else None (the folder is removed)."""
    folder = Path(tempfile.mkdtemp(prefix="sigmascope-check-"))
    try:
        result = _check(port, pings, folder)
    except RigError as error:
        if not _heard_from(folder):
            shutil.rmtree(folder, ignore_errors=True)
        elif str(folder) not in str(error):  # (a lost link's message names it already)
            error.args = (f"{error}; the check's journal is in {folder}",)
        raise
    except BaseException:  # Ctrl-C, or a bug: nothing the rig did to keep
        shutil.rmtree(folder, ignore_errors=True)
        raise
    if result["sensors"]["sane"]:
        shutil.rmtree(folder, ignore_errors=True)
    else:
        result["journal"] = str(folder)
    return result


def _heard_from(folder: Path) -> bool:
    """Whether the journal in ``folder`` holds any byte received from the rig."""
    log = folder / "bytes.log"
    return log.exists() and any(direction == Journal.RECEIVED for direction, _, _ in Journal.read_bytes(log))


def _check(port: str, pings: int, folder: Path) -> dict:
    rig = Rig(port, folder)
    with rig.session():
        info = rig.info
        state = rig.request("DISARM")
        times = []
        for token in range(pings):
            began = time.perf_counter()
            rig.request("PING", token=token)
            times.append((time.perf_counter() - began) * 1e3)
        problems = []
        if abs(state["velocity"]) > REST_VELOCITY:
            problems.append(f"velocity {state['velocity']} counts/s while disarmed")
        if abs(state["measured_ma"]) > REST_CURRENT_MA:
            problems.append(f"current {state['measured_ma']} mA while disarmed")
        rejected = rig.decoder.rejected_total
    times = np.asarray(times)
    return {
        "port": port,
        "info": dict(info.__dict__),
        "sensors": {"position": state["position"], "velocity": state["velocity"], "measured_ma": state["measured_ma"],
                    "status": state["status"], "sane": not problems, "why": "; ".join(problems)},
        "round_trip_ms": {"median": float(np.median(times)), "p99": float(np.percentile(times, 99)),
                          "max": float(times.max())},
        "rejected_frames": rejected,
        "journal": None,
    }
