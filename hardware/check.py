"""``sigmascope hardware check``: what a rig says it is, whether its sensors look sane at rest,
and the round-trip latency of the line (PING to PONG)."""

from __future__ import annotations

import tempfile
import time

import numpy as np

from sigmascope.hardware.driver import Rig

REST_VELOCITY = 2000  # counts/s: faster than this, the arm is not at rest (or the encoder is broken)
REST_CURRENT_MA = 100  # disarmed, the current sensor should read about zero


def check(port: str, pings: int = 200) -> dict:
    """INFO, one STATE disarmed, and ``pings`` timed round trips; journal in a temporary folder."""
    rig = Rig(port, tempfile.mkdtemp(prefix="sigmascope-check-"))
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
        "journal": str(rig.journal.folder),
    }
