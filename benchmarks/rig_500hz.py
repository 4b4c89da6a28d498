"""Benchmark: the host driver at 500 Hz against the emulated rig, for a minute.

    .venv/bin/python benchmarks/rig_500hz.py [--seconds 60] [--rate 500]

The emulator runs in its own process (``sigmascope hardware emulate``), as for a user without
a rig. The driver runs one episode of ``--seconds`` x ``--rate`` steps, a constant 200 mA
command with the journal on, and the script reports:

- missed deadlines: steps that began more than half a period late;
- lost samples: steps whose STATE did not arrive before the next deadline;
- round-trip latency p50 / p99 / max: a CMD sent to its STATE received.

The peer is the plain way: the same request and response loop written directly on pyserial in
the main thread, with no reader thread, no journal and no checks, on the same deadlines, against
the same emulator. The ratio of the two medians is what the driver's machinery costs.
"""

from __future__ import annotations

import argparse
import json
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

from sigmascope.hardware import protocol as p
from sigmascope.hardware.driver import Rig


def emulator():
    process = subprocess.Popen([sys.executable, "-m", "sigmascope", "hardware", "emulate"], cwd=ROOT,
                               stdout=subprocess.PIPE, text=True)
    port = re.search(r"emulated rig on (\S+)", process.stdout.readline()).group(1)
    return process, port


def stop(process) -> dict:
    process.send_signal(signal.SIGINT)
    out, _ = process.communicate(timeout=30)
    return json.loads(out.strip().splitlines()[-1])


def ours(port: str, steps: int, rate: float) -> dict:
    with Rig(port, tempfile.mkdtemp(prefix="rig-bench-")).session() as rig:
        episode = rig.episode(lambda state: 200.0, steps=steps, rate_hz=rate)
    latency = np.asarray(episode.latency_s) * 1e3
    return {"steps": steps, "missed_deadlines": episode.missed_deadlines, "lost_samples": episode.missing,
            "sequence_gaps": episode.sequence_gaps, "p50_ms": float(np.median(latency)),
            "p99_ms": float(np.percentile(latency, 99)), "max_ms": float(latency.max())}


def plain(port: str, steps: int, rate: float) -> dict:
    """The peer: pyserial, one thread, read until the STATE of each CMD or the next deadline."""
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--rate", type=float, default=500.0)
    args = parser.parse_args()
    steps = int(args.seconds * args.rate)
    results = {}
    for name, loop in (("sigmascope", ours), ("plain pyserial", plain)):
        process, port = emulator()
        try:
            results[name] = loop(port, steps, args.rate)
        finally:
            results[name]["emulator_rejected_frames"] = stop(process)["rejected_frames"]
    results["p50_ratio"] = results["sigmascope"]["p50_ms"] / results["plain pyserial"]["p50_ms"]
    print(json.dumps(results))
    for name in ("sigmascope", "plain pyserial"):
        r = results[name]
        print(f"{name:15s} {r['steps']} steps at {args.rate:.0f} Hz: missed deadlines {r['missed_deadlines']}, "
              f"lost samples {r['lost_samples']}, round trip p50 {r['p50_ms']:.2f} ms, p99 {r['p99_ms']:.2f} ms, "
              f"max {r['max_ms']:.2f} ms")
    print(f"p50 ratio sigmascope / plain: {results['p50_ratio']:.2f}")


if __name__ == "__main__":
    main()
