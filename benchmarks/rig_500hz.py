"""Benchmark: the host driver at 500 Hz against the emulated rig, for a minute; and, with
``--timings``, the wall-clock figures the test suite does not assert.

    .venv/bin/python benchmarks/rig_500hz.py [--seconds 60] [--rate 500] [--no-load] [--realtime]
                                             [--emulators python,firmware]
    .venv/bin/python benchmarks/rig_500hz.py --timings [--repeats 5]

The emulator runs in its own process (``sigmascope hardware emulate``, and with ``--firmware``
the reference C firmware behind the pseudo-terminal), as for a user without a rig, while a
CPU-bound process (a Python busy loop, which ends by itself after the benchmark's length)
occupies one of the machine's cores, unless ``--no-load``. Against each emulator the driver
runs one episode of ``--seconds`` x ``--rate`` steps, a constant 200 mA command with the
journal on, and the script reports:

- missed deadlines: steps that began more than half a period late;
- lost samples: steps whose STATE did not arrive before the next deadline;
- round-trip latency p50 / p99 / max: a CMD sent to its STATE received;
- where the lost samples went (``where_the_time_went``: the control loop, the emulator, the
  reader thread or the hand-over to the loop), from the driver's journal;
- the CPU time the hypervisor took from this machine meanwhile (/proc/stat's steal).

With ``--realtime`` the emulators and the driver run under SCHED_FIFO (``hardware emulate
--realtime``, ``Rig(realtime=True)``); it needs root, CAP_SYS_NICE or an rtprio limit.

The peer is the plain way: the same request and response loop written directly on pyserial in
the main thread, with no reader thread, no journal and no checks, on the same deadlines, against
the same emulator. The ratio of the two medians is what the driver's machinery costs.

``--timings`` runs, ``--repeats`` times, the scenarios of tests/test_hardware.py whose timing
the tests once asserted and no longer do (on a loaded machine it moves; the tests check what
holds however slow the machine is), and prints each run and the medians over the runs:

- 100 Hz, in-process emulator, 100 steps of 300 mA: the median step interval (ms), the span
  from the first sample to the last (s), the missing samples;
- 500 Hz, emulator in its own process, 500 steps of 200 mA: the lost-sample fraction, the
  missed deadlines, the round-trip latency median (ms);
- the reset: the seconds ``Rig.reset(rest_time=0.3)`` takes to damp a pumped swing to rest;
- ``hardware check``'s PING round trip median (ms), 50 pings.

Beside each median it prints the bound the tests used to assert and in how many runs it held.
Everything is bounded (finite episodes, the reset's timeout, timeouts on the emulator's start
and stop) and runs on pseudo-terminals only.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import select
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from sigmascope.hardware import protocol as p
from sigmascope.hardware.check import check
from sigmascope.hardware.driver import Rig
from sigmascope.hardware.emulator import Emulator
from sigmascope.hardware.journal import Journal

ROOT = Path(__file__).resolve().parent.parent
START_TIMEOUT = 60.0  # s for `sigmascope hardware emulate` to say its port (it imports numpy and the model)


def emulator(*arguments):
    process = subprocess.Popen([sys.executable, "-m", "sigmascope", "hardware", "emulate", *arguments], cwd=ROOT,
                               stdout=subprocess.PIPE, text=True)
    ready, _, _ = select.select([process.stdout], [], [], START_TIMEOUT)
    match = re.search(r"emulated rig on (\S+)", process.stdout.readline()) if ready else None
    if match is None:
        process.kill()
        process.wait()
        raise SystemExit(f"the emulator did not start within {START_TIMEOUT:.0f} s")
    return process, match.group(1)


def stop(process) -> dict:
    process.send_signal(signal.SIGINT)
    try:
        out, _ = process.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
        raise
    return json.loads(out.strip().splitlines()[-1])


# -- the minute-long comparison with a plain pyserial loop ---------------------------------------


def ours(port: str, steps: int, rate: float, realtime: bool = False) -> dict:
    journal = Path(tempfile.mkdtemp(prefix="rig-bench-"))
    with Rig(port, journal, realtime=realtime).session() as rig:
        episode = rig.episode(lambda state: 200.0, steps=steps, rate_hz=rate)
    latency = np.asarray(episode.latency_s) * 1e3
    return {"steps": steps, "missed_deadlines": episode.missed_deadlines, "lost_samples": episode.missing,
            "sequence_gaps": episode.sequence_gaps, "p50_ms": float(np.median(latency)),
            "p99_ms": float(np.percentile(latency, 99)), "max_ms": float(latency.max()),
            "where": where_the_time_went(journal, episode)}


def where_the_time_went(journal: Path, episode) -> dict:
    """The profile of the late steps, from the journal alone: for each step, the host times at
    which its CMD was written and its STATE read (the reader thread stamps every chunk), and the
    STATE's device timestamp, on the host's clock by the smallest one-way delay seen. Each lost
    sample is put down to the first part of its round trip that ran past the step's deadline:

    - ``loop``: the control loop wrote the CMD late (it woke late, or the last step overran);
    - ``device``: the emulator answered after the deadline (its process was not running);
    - ``reader``: the STATE was on the line in time, the reader thread read it late;
    - ``handover``: the reader had it in time, the control loop took it from the queue late.

    Beside the counts, the p99 and max over all steps of each part's delay (ms)."""
    sent, answered, decoder = {}, {}, p.Decoder()
    for direction, stamp, data in Journal.read_bytes(journal / "bytes.log"):
        if direction == Journal.SENT:
            message = p.decode(data[:-1])
            if message.kind == "CMD":
                sent[message.seq] = stamp
            continue
        for message in decoder.feed(data):
            if message.kind == "STATE":
                answered.setdefault(message["ack_seq"], (stamp, message.timestamp_us * 1e-6))
    steps = [json.loads(line) for line in (journal / "samples.jsonl").read_text().splitlines()]
    steps = sorted((r["step"], r["seq"], r.get("event") == "missing sample") for r in steps
                   if "step" in r and "seq" in r and r.get("event") in (None, "missing sample"))
    period = 1.0 / episode.rate_hz
    kept = [seq for _, seq, missing in steps if not missing]
    began = float(np.median([sent[seq] - t for seq, t in zip(kept, episode.host_time)]))  # on the journal's clock
    offset = min(read - device for read, device in answered.values())  # device clock to host clock
    parts = {"loop": [], "device": [], "reader": [], "handover": [
        began + t + latency - answered[seq][0] for seq, t, latency in zip(kept, episode.host_time, episode.latency_s)]}
    blamed = dict.fromkeys(parts, 0) | {"never answered": 0}
    for step, seq, missing in steps:
        start, deadline = began + step * period, began + (step + 1) * period
        if seq not in answered:
            blamed["never answered"] += missing
            continue
        read, device = answered[seq][0], answered[seq][1] + offset
        parts["loop"].append(sent[seq] - start)
        parts["device"].append(device - sent[seq])
        parts["reader"].append(read - device)
        if missing:
            blamed["loop" if sent[seq] > deadline else "device" if device > deadline
                   else "reader" if read > deadline else "handover"] += 1
    delays = {part: {"p99_ms": float(np.percentile(values, 99) * 1e3), "max_ms": float(np.max(values) * 1e3)}
              for part, values in parts.items() if values}
    return {"lost_samples_blamed_on": blamed, "delays": delays}


def plain(port: str, steps: int, rate: float, realtime: bool = False) -> dict:
    """The peer: pyserial, one thread, read until the STATE of each CMD or the next deadline.
    Always at the default policy, ``realtime`` or not: it busy-polls, and under SCHED_FIFO it
    starves the kernel's worker that moves the pseudo-terminal's bytes (2 s of it lost 583 of
    1000 samples so)."""
    import serial

    link = serial.Serial(port, 1_000_000, timeout=0)
    decoder = p.Decoder()

    def answer(seq, deadline):
        while time.monotonic() < deadline:
            data = link.read(link.in_waiting or 1)
            for message in decoder.feed(data):
                if message.kind in ("STATE", "INFO") and (message.kind == "INFO" or message["ack_seq"] == seq):
                    return message
        return None

    link.write(p.encode("HELLO", 1, 0, protocol=1))
    answer(1, time.monotonic() + 1)
    link.write(p.encode("ARM", 2, 0))
    answer(2, time.monotonic() + 1)
    period, began = 1.0 / rate, time.monotonic()
    latency, lost, late = [], 0, 0
    for step in range(steps):
        deadline = began + step * period
        wait = deadline - time.monotonic()
        if wait < -0.5 * period:
            late += 1
        elif wait > 0:
            time.sleep(wait)
        seq = (step + 3) & 0xFFFF
        sent = time.monotonic()
        link.write(p.encode("CMD", seq, 0, current_ma=200))
        if answer(seq, began + (step + 1) * period) is None:
            lost += 1
        else:
            latency.append((time.monotonic() - sent) * 1e3)
    link.write(p.encode("DISARM", (steps + 3) & 0xFFFF, 0))
    link.close()
    latency = np.asarray(latency)
    return {"steps": steps, "missed_deadlines": late, "lost_samples": lost, "p50_ms": float(np.median(latency)),
            "p99_ms": float(np.percentile(latency, 99)), "max_ms": float(latency.max())}


# -- --timings: what tests/test_hardware.py once asserted on the wall clock ---------------------

# (what, unit, the bound the tests asserted and a test of a value against it; None: never asserted)
MEASURES = {
    "interval_100hz_ms": ("100 Hz: median step interval", "ms", "9 to 11 ms", lambda v: 9 < v < 11),
    "span_100hz_s": ("100 Hz: first to last sample", "s", "over 0.9 s", lambda v: v > 0.9),
    "missing_100hz": ("100 Hz: missing samples of 100", "", "at most 1", lambda v: v <= 1),
    "lost_500hz": ("500 Hz: lost-sample fraction", "", "at most 0.2", lambda v: v <= 0.2),
    "missed_deadlines_500hz": ("500 Hz: missed deadlines of 500", "", None, None),
    "latency_500hz_ms": ("500 Hz: round-trip latency median", "ms", "under 2 ms", lambda v: v < 2),
    "reset_s": ("reset: damping a swing to rest", "s", "under 15 s", lambda v: v < 15),
    "ping_ms": ("check: PING round trip median", "ms", "under 5 ms", lambda v: v < 5),
}


def at_100_hz(journal: Path) -> dict:
    """The 100 Hz test's episode: in-process emulator (its GIL shared with the driver)."""
    with Emulator() as emulated, Rig(emulated.path, journal / "100hz").session() as rig:
        rig.zero()
        episode = rig.episode(lambda state: 300.0, steps=100, rate_hz=100)
    sent = np.asarray(episode.host_time)
    return {"interval_100hz_ms": float(np.median(np.diff(sent)) * 1e3), "span_100hz_s": float(sent[-1] - sent[0]),
            "missing_100hz": episode.missing}


def reset_time(journal: Path) -> dict:
    """The reset test's swing, pumped for 1.5 s, then damped to rest (bounded by the reset's timeout)."""
    with Emulator() as emulated, Rig(emulated.path, journal / "reset").session() as rig:
        rig.episode(lambda state: 900.0 if (state is None or state["velocity"] >= 0) else -900.0,
                    steps=150, rate_hz=100)
        return {"reset_s": rig.reset(rest_time=0.3, timeout=30)}


def at_500_hz(port: str, journal: Path) -> dict:
    """The 500 Hz test's episode, against the emulator's own process."""
    with Rig(port, journal / "500hz").session() as rig:
        rig.zero()
        episode = rig.episode(lambda state: 200.0, steps=500, rate_hz=500)
    return {"lost_500hz": episode.missing / 500, "missed_deadlines_500hz": episode.missed_deadlines,
            "latency_500hz_ms": float(np.median(episode.latency_s) * 1e3)}


def timings(repeats: int) -> None:
    runs = []
    for run in range(repeats):
        with tempfile.TemporaryDirectory(prefix="rig-timings-") as folder:
            journal = Path(folder)
            measured = {**at_100_hz(journal), **reset_time(journal)}
            process, port = emulator()
            try:
                measured.update(at_500_hz(port, journal))
                measured["ping_ms"] = check(port, pings=50)["round_trip_ms"]["median"]
            finally:
                stop(process)
        runs.append(measured)
        print(json.dumps({"run": run, **measured}), flush=True)
    print(f"medians of {repeats} runs:")
    for key, (what, unit, bound, holds) in MEASURES.items():
        values = [run[key] for run in runs]
        asserted = ("never asserted" if holds is None
                    else f"the tests asserted {bound}, held in {sum(map(holds, values))} of {repeats} runs")
        print(f"  {what:36s} {np.median(values):8.3f} {unit:2s}  (range {min(values):.3f} to {max(values):.3f}; "
              f"{asserted})")


def stolen_ms() -> float:
    """The time the hypervisor has taken from this virtual machine's CPUs since boot (the
    ``steal`` column of /proc/stat, in ms; 0 where there is none): time in which no process
    here ran, whatever its priority."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
        return int(fields[8]) * 1000 / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def cpu_load(seconds: float):
    """A process that keeps one core busy for ``seconds`` and then ends by itself."""
    program = f"import time\nend = time.monotonic() + {seconds!r}\nwhile time.monotonic() < end:\n    pass\n"
    return subprocess.Popen([sys.executable, "-c", program])


EMULATOR_FLAGS = {"python": [], "firmware": ["--firmware"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--rate", type=float, default=500.0)
    parser.add_argument("--no-load", action="store_true", help="no CPU-bound process beside the benchmark")
    parser.add_argument("--emulators", default="python,firmware", help="which emulators, in order (python,firmware)")
    parser.add_argument("--realtime", action="store_true",
                        help="the emulators (hardware emulate --realtime) and the driver (Rig(realtime=True)) under "
                             "SCHED_FIFO; the plain loop stays at the default policy")
    parser.add_argument("--timings", action="store_true",
                        help="the timings tests/test_hardware.py does not assert, instead of the comparison")
    parser.add_argument("--repeats", type=int, default=5, help="runs of --timings (medians over them)")
    args = parser.parse_args()
    if args.timings:
        timings(args.repeats)
        return
    steps = int(args.seconds * args.rate)
    kinds = [kind.strip() for kind in args.emulators.split(",")]
    if not kinds or any(kind not in EMULATOR_FLAGS for kind in kinds):
        raise SystemExit(f"--emulators takes a list of {', '.join(EMULATOR_FLAGS)}")
    combinations = [(kind, name, loop) for kind in kinds for name, loop in (("sigmascope", ours), ("plain", plain))]
    load = None if args.no_load else cpu_load(len(combinations) * (args.seconds + 30))
    results = {"load": "none" if load is None else "one core busy", "realtime": args.realtime}
    try:
        for kind, name, loop in combinations:
            process, port = emulator(*EMULATOR_FLAGS[kind], *(["--realtime"] if args.realtime else []))
            stolen = stolen_ms()
            try:
                result = loop(port, steps, args.rate, args.realtime)
            finally:
                result_rejected = stop(process)["rejected_frames"]
            results[f"{name} / {kind}"] = {**result, "emulator_rejected_frames": result_rejected,
                                           "stolen_ms": stolen_ms() - stolen}
    finally:
        if load is not None:
            load.kill()
            load.wait()
    print(json.dumps(results))
    print(f"{steps} steps at {args.rate:.0f} Hz each, load: {results['load']}, "
          f"{'SCHED_FIFO' if args.realtime else 'the default scheduling'}")
    for kind, name, _ in combinations:
        r = results[f"{name} / {kind}"]
        print(f"  {name:10s} against the {kind:8s} emulator: missed deadlines {r['missed_deadlines']}, lost samples "
              f"{r['lost_samples']}, round trip p50 {r['p50_ms']:.2f} ms, p99 {r['p99_ms']:.2f} ms, "
              f"max {r['max_ms']:.2f} ms; {r['stolen_ms']:.0f} ms stolen by the hypervisor")
        if "where" in r:
            delays = ", ".join(f"{part} {d['p99_ms']:.2f} / {d['max_ms']:.2f}"
                               for part, d in r["where"]["delays"].items())
            print(f"    lost samples blamed on {r['where']['lost_samples_blamed_on']}; p99 / max delay (ms): {delays}")
    for kind in kinds:
        ratio = results[f"sigmascope / {kind}"]["p50_ms"] / results[f"plain / {kind}"]["p50_ms"]
        print(f"  p50 ratio sigmascope / plain against the {kind} emulator: {ratio:.2f}")
    print("  target: zero lost samples and zero missed deadlines for sigmascope against the firmware emulator")


if __name__ == "__main__":
    main()
