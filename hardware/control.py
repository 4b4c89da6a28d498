"""The rig's control loops, on absolute deadlines (step k begins at began + k / rate, so a late
step does not push the later ones back): an episode of a controller, and the reset that damps
the swing to rest between episodes.

An episode sends CMD and waits, until the next step's deadline, for the STATE whose ack_seq is
that CMD. Faster than real time (``Rig.speed`` above 1, against an emulator in lock-step) the
deadlines come ``speed`` times closer, a STATE is awaited for at least ``REPLY_TIMEOUT``
whatever the deadline, and the reset counts its time in control periods, the device's time.

A sample that does not arrive is counted as missing and the episode flagged invalid; it is
never silently dropped. Gaps in the device's sequence numbers (frames lost on the line)
and corrupt frames are counted too. A NaN or infinite command becomes zero and aborts the
episode; a NACK (the device disarmed itself: a watchdog, a reboot) aborts it and says why.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from sigmascope.hardware import protocol as p
from sigmascope.hardware.errors import LinkLost, Refused, RigError
from sigmascope.hardware.link import answers, realtime_priority


class Rig(Protocol):
    """What the loops here use of a connected rig (``driver.Rig`` is one): they run inside its
    ``episode`` and ``reset``, so they take it by what it does, not by its class, and the driver
    imports them without being imported back."""

    speed: float  # 1: real time; above 1, an emulator in lock-step faster than it
    realtime: bool  # ask the OS for real-time priority during the steps
    info: Any  # the rig's INFO reply (counts_per_rev, boot_id, ...), None before it came
    last_state: dict | None  # the latest STATE's fields
    lost: RigError | None  # why the link was lost, None while it holds
    sequence_gaps: int  # STATE sequence numbers skipped so far
    decoder: Any  # the frame decoder (rejected_total: frames refused so far)
    journal: Any  # the run's journal (note, sync)

    def arm(self) -> None: ...

    def disarm(self) -> None: ...

    def command(self, current_ma: float) -> tuple[int, str | None]: ...

    def send(self, kind: str, **fields) -> int: ...

    def wait_for(self, accept: Callable[[p.Message], bool], deadline: float) -> p.Message | None: ...

REPLY_TIMEOUT = 0.25  # s for a STATE faster than real time, where the deadlines are closer than a round trip


@dataclass
class Episode:
    """What one episode measured, step by step, and whether it can be trusted."""

    rate_hz: float
    position: list[int] = field(default_factory=list)  # counts, at each step's STATE
    velocity: list[int] = field(default_factory=list)  # counts / s
    command_ma: list[int] = field(default_factory=list)
    applied_ma: list[int] = field(default_factory=list)
    host_time: list[float] = field(default_factory=list)  # s since the episode began
    device_time_us: list[int] = field(default_factory=list)  # the STATE's own timestamp, the device's clock
    missing: int = 0  # steps whose STATE never came
    missed_deadlines: int = 0  # steps that began late
    sequence_gaps: int = 0  # device frames lost on the line
    rejected_frames: int = 0  # corrupt frames received during the episode
    aborted: str | None = None  # why the episode stopped early
    latency_s: list[float] = field(default_factory=list)  # CMD sent to its STATE received

    @property
    def valid(self) -> bool:
        return self.missing == 0 and self.sequence_gaps == 0 and self.aborted is None

    def angles(self, counts_per_rev: int) -> np.ndarray:
        return np.asarray(self.position, dtype=float) * 2 * np.pi / counts_per_rev

    def velocities(self, counts_per_rev: int) -> np.ndarray:
        return np.asarray(self.velocity, dtype=float) * 2 * np.pi / counts_per_rev


def run_episode(rig: Rig, controller: Callable[[p.Message], float], steps: int, rate_hz: float) -> Episode:
    """``steps`` control steps at ``rate_hz`` (``Rig.episode``): armed for the episode, disarmed
    and the journal synced after it, however it ends."""
    period = 1.0 / rate_hz / rig.speed  # wall seconds per step (0 at infinite speed)
    result = Episode(rate_hz)
    gaps0, rejected0 = rig.sequence_gaps, rig.decoder.rejected_total
    rig.arm()
    began = time.monotonic()
    try:
        with realtime_priority(rig.realtime):  # the steps only: the journal's fsync below runs as before
            for step in range(steps):
                if period:
                    _wait_for_deadline(result, began + step * period, period)
                if not _control_step(rig, controller, result, step, began, period):
                    break
    except LinkLost as error:
        result.aborted = str(error)
        raise
    finally:
        if rig.lost is None:  # first: an fsync can outlast the watchdog while still armed
            with contextlib.suppress(RigError):
                rig.disarm()
        result.sequence_gaps = rig.sequence_gaps - gaps0
        result.rejected_frames = rig.decoder.rejected_total - rejected0
        rig.journal.note(event="episode", steps=steps, rate_hz=rate_hz, missing=result.missing,
                         sequence_gaps=result.sequence_gaps, rejected_frames=result.rejected_frames,
                         missed_deadlines=result.missed_deadlines, aborted=result.aborted, valid=result.valid)
        rig.journal.sync()
    return result


def _wait_for_deadline(result: Episode, deadline: float, period: float) -> None:
    """Sleep until the step's deadline; a step more than half a period late starts at once."""
    late = time.monotonic() - deadline
    if late > 0.5 * period:
        result.missed_deadlines += 1
    else:
        time.sleep(max(0.0, -late))


def _control_step(rig: Rig, controller: Callable[[p.Message], float], result: Episode, step: int,
                  began: float, period: float) -> bool:
    """One CMD and its STATE, awaited until the next step's deadline, recorded in ``result``;
    False if the episode must stop (a non-finite command, a refusal)."""
    wanted, problem = rig.command(float(controller(rig.last_state)))
    if problem is not None:
        rig.send("CMD", current_ma=0)
        result.aborted = problem
        return False
    sent_at = time.monotonic()
    seq = rig.send("CMD", current_ma=wanted)
    deadline = began + (step + 1) * period
    if rig.speed != 1.0:
        deadline = max(deadline, sent_at + REPLY_TIMEOUT)
    state = rig.wait_for(lambda m: answers(m, seq), deadline)
    if state is not None and state.kind == "NACK":  # disarmed under us: a watchdog, a reboot
        result.aborted = f"the rig refused CMD: {p.NACK_REASONS.get(state['reason'], state['reason'])}"
        rig.journal.note(event="refused", step=step, seq=seq, reason=result.aborted)
        return False
    if state is None:
        result.missing += 1
        rig.journal.note(event="missing sample", step=step, seq=seq)
        return True
    result.latency_s.append(time.monotonic() - sent_at)
    result.position.append(state["position"])
    result.velocity.append(state["velocity"])
    result.command_ma.append(wanted)
    result.applied_ma.append(state["applied_ma"])
    result.host_time.append(sent_at - began)
    result.device_time_us.append(state.timestamp_us)
    rig.journal.note(step=step, seq=seq, command_ma=wanted, position=state["position"],
                     velocity=state["velocity"], applied_ma=state["applied_ma"], status=state["status"])
    return True


def damp_to_rest(rig: Rig, gain_ma_per_rad_s: float, rest_speed: float, rest_time: float, timeout: float,
                 rate_hz: float) -> float:
    """``Rig.reset``: current = -gain x velocity until the speed stays under ``rest_speed`` rad/s
    for ``rest_time`` s; the seconds it took. ``RigError`` after ``timeout`` s."""
    if rig.info is None:
        raise RigError("connect first")
    scale = 2 * np.pi / rig.info.counts_per_rev
    rig.arm()
    began = time.monotonic()
    resting_since = None
    real_time = rig.speed == 1.0
    try:
        step = 0
        while True:
            # Seconds since the reset began: the wall clock's in real time, else the control periods run.
            now = time.monotonic() - began if real_time else step / rate_hz
            if now > timeout:
                raise RigError(f"the arm did not come to rest within {timeout:.0f} s")
            velocity = rig.last_state["velocity"] * scale if rig.last_state is not None else 0.0
            if abs(velocity) < rest_speed:
                resting_since = resting_since if resting_since is not None else now
                if now - resting_since >= rest_time:
                    return now
            else:
                resting_since = None
            seq = rig.send("CMD", current_ma=rig.command(-gain_ma_per_rad_s * velocity)[0])
            period = 1.0 / rate_hz / rig.speed
            deadline = began + (step + 1) * period
            if not real_time:
                deadline = max(deadline, time.monotonic() + REPLY_TIMEOUT)
            reply = rig.wait_for(lambda m, seq=seq: answers(m, seq), deadline)
            if reply is not None and reply.kind == "NACK":
                raise Refused("the reset's CMD", reply["reason"])
            step += 1
            if period:
                time.sleep(max(0.0, began + step * period - time.monotonic()))
    finally:
        with contextlib.suppress(RigError):
            rig.disarm()
