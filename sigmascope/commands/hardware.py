"""``sigmascope hardware emulate|check|train``: the physical pendulum. An emulated rig on a
pseudo-terminal, a check of a rig's sensors and latency, and Guided-ES training on a rig (or an
emulated one), checkpointed after every episode."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from sigmascope.commands.common import (
    UsageError,
    check_writable,
    fraction,
    integer_in,
    number,
    positive_int,
    until_interrupted,
)

NAME = "hardware"
HELP = "the physical pendulum: emulate a rig, check one, train on one"


def add_arguments(parser) -> None:
    actions = parser.add_subparsers(dest="hardware_command", metavar="ACTION", required=True)
    emulate = actions.add_parser("emulate", help="an emulated rig on a pseudo-terminal, until Ctrl-C")
    emulate.add_argument("--corrupt-rate", type=fraction, default=0.0, help="probability a sent byte is altered")
    emulate.add_argument("--drop-rate", type=fraction, default=0.0, help="probability a sent frame is lost")
    emulate.add_argument("--stall-at", type=seconds, help="the firmware stops reading at this time (s)")
    emulate.add_argument("--stall-for", type=seconds, default=0.2, help="for this long (s, default 0.2)")
    emulate.add_argument("--unplug-at", type=seconds, help="the line goes dead at this time (s)")
    emulate.add_argument("--reboot-at", type=seconds, help="the firmware reboots at this time (s)")
    emulate.add_argument("--seed", type=seed, default=0, help="seed of the faults and the sensor noise")
    emulate.add_argument("--firmware", action="store_true",
                         help="run the reference C firmware (built with the system's C compiler, cached) instead of "
                              "the Python emulator (a stall and an unplug in its own time, damaged and lost frames "
                              "by a relay in front of it)")
    emulate.add_argument("--lockstep", type=rate_hz, metavar="HZ",
                         help="a virtual clock in lock-step with a host controlling at HZ: each CMD moves the device "
                              "time by one control period (the host may then run faster than real time)")
    emulate.add_argument("--realtime", action="store_true",
                         help="run the emulator under the SCHED_FIFO real-time policy, above the driver's, as a "
                              "rig's own microcontroller is never kept waiting by the host's other work (Linux; "
                              "needs root, CAP_SYS_NICE or an rtprio limit)")
    check = actions.add_parser("check", help="INFO, sensor sanity and round-trip latency of a rig")
    check.add_argument("--port", required=True, help="the serial port (e.g. /dev/ttyACM0, or an emulator's)")
    check.add_argument("--pings", type=positive_int, default=200, help="round trips to time (default 200)")
    check.add_argument("--json", action="store_true", help="print one JSON object")
    train = actions.add_parser("train", help="train the swing-up on a rig, checkpointed after every episode")
    _add_train_arguments(train)


def _add_train_arguments(train) -> None:
    where = train.add_mutually_exclusive_group(required=True)
    where.add_argument("--port", help="the rig's serial port")
    where.add_argument("--emulate", action="store_true", help="on an emulated rig started for the purpose")
    train.add_argument("--optimizer", choices=("guided-es", "vanilla-es", "cma-es"), default="guided-es",
                       help="kurenkov2021's Guided-ES (JAX twin surrogate), vanilla ES or CMA-ES, with its "
                            "hyperparameters (CMA-ES resumes by replaying its told populations)")
    train.add_argument("--surrogate", choices=("steps", "gradient"), default="steps",
                       help="Guided-ES's surrogate: 10 steps of its own rule in the twin (Algorithm 2) "
                            "or its raw gradient")
    train.add_argument("--iterations", type=positive_int, default=50, help="iterations (default 50)")
    train.add_argument("--episode-steps", type=positive_int, default=500,
                       help="control steps per episode (default 500)")
    train.add_argument("--rate", type=positive_rate, default=100.0, help="control rate, Hz (default 100)")
    train.add_argument("--current-limit", type=positive_int, default=1000, help="host's current limit, mA")
    train.add_argument("--firmware", action="store_true", help="with --emulate: the reference C firmware emulated")
    train.add_argument("--speed", type=speed, default=1.0,
                       help="with --emulate: the emulated rig in lock-step (its clock moves one control period per "
                            "command) and the episodes this many times faster than real time, or 'max' (default 1: "
                            "real time)")
    train.add_argument("--realtime", action="store_true",
                       help="the driver's reader thread and control loop under the SCHED_FIFO real-time policy "
                            "(and with --emulate the emulator above them), so that other work cannot delay a step "
                            "(Linux; needs root, CAP_SYS_NICE or an rtprio limit)")
    train.add_argument("--seed", type=seed, default=0, help="seed of the start policy and the optimizer")
    train.add_argument("--out", required=True, type=Path, help="folder for the checkpoint, the log and the journal")


# -- values of the flags (argparse's one-line usage error, exit 2, on a bad one) -----------------

SEED_MAX = 2**32 - 1  # the firmware emulator's seed is a C integer: one range for both emulators


def seconds(text: str) -> float:
    """A time or a duration of device time: finite and not negative."""
    value = number(text)
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"expected a finite number of seconds >= 0, got {text!r}")
    return value


def positive_rate(text: str) -> float:
    value = number(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a finite rate in Hz > 0, got {text!r}")
    return value


def seed(text: str) -> int:
    return integer_in(text, 0, SEED_MAX, f"an integer seed in 0..{SEED_MAX}")


def rate_hz(text: str) -> float:
    from sigmascope.hardware.emulator import lockstep_ticks

    value = positive_rate(text)
    try:
        lockstep_ticks(value)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return value


def speed(text: str) -> float:
    if text == "max":
        return math.inf
    value = number(text)
    if not value >= 1:
        raise argparse.ArgumentTypeError(f"expected a speed of at least 1 (real time) or 'max', got {text!r}")
    return value


def extras(args) -> list[str]:
    return ["hardware"] if args.hardware_command in ("check", "train") else []


def run(args) -> int:
    return {"emulate": _emulate, "check": _check, "train": _train}[args.hardware_command](args)


def _train(args) -> int:
    """Guided-ES (or vanilla ES, or CMA-ES) on a rig, one episode at a time; resumes from --out."""
    import contextlib

    from sigmascope.hardware import rig as rig_task
    from sigmascope.hardware.driver import Rig
    from sigmascope.hardware.emulator import Emulator, EmulatorOptions, lockstep_ticks
    from sigmascope.hardware.firmware_emulator import FirmwareEmulator
    from sigmascope.hardware.link import DEVICE_PRIORITY, realtime_priority
    from sigmascope.hardware.train import RECORD, costs, train
    from sigmascope.landscapes.mujoco import pendulum
    from sigmascope.landscapes.mujoco.policy import Policy
    from sigmascope.recipes import kurenkov2021

    method = next(m for m in kurenkov2021.METHODS if m.slug == args.optimizer)
    if (args.firmware or args.speed != 1.0) and not args.emulate:
        raise UsageError("--firmware and --speed apply to --emulate (a real rig runs in real time)")
    ticks = None  # the wall clock; with --speed, lock-step: the device clock moves whole ticks per command
    if args.speed != 1.0:
        try:
            ticks = lockstep_ticks(args.rate)
        except ValueError as error:
            raise UsageError(f"--speed: {error}") from None
    check_writable(args.out)
    with contextlib.ExitStack() as stack:
        port = args.port
        if args.emulate:
            options = EmulatorOptions(lockstep_ticks=ticks)
            with realtime_priority(args.realtime, DEVICE_PRIORITY):  # its threads and process inherit it
                port = stack.enter_context(FirmwareEmulator(options) if args.firmware else Emulator(options)).path
            pace = "" if args.speed == 1.0 else ", in lock-step, " + (
                "as fast as the round trips go" if math.isinf(args.speed) else f"{args.speed:g} x real time")
            print(f"emulated rig on {port}{pace}", flush=True)
        rig = stack.enter_context(Rig(port, args.out / "journal", current_limit_ma=args.current_limit,
                                      speed=args.speed, realtime=args.realtime).session())
        rig.reset(rest_time=0.5)
        rig.zero()  # hanging at rest is phi = 0, the task's frame
        policy = Policy.mlp(2 * pendulum.HISTORY, pendulum.HIDDEN, 1, squash=True)
        task = rig_task.RigTask(rig, policy, steps=args.episode_steps, rate_hz=args.rate)
        # Algorithm 2's steps take the run's own rule (CMA-ES has none, and never asks the twin).
        rule, rule_name = method.simulator_rule() if method.slug != "cma-es" else (None, None)
        landscape = rig_task.make(task, surrogate=args.surrogate, simulator_rule=rule, simulator_rule_name=rule_name)
        record = train(landscape, method.optimizer(), args.iterations, args.out, seed=args.seed,
                       start=policy.initial(seed=args.seed), progress=lambda line: print(line, flush=True))
    print(f"cost of the mean by iteration, the final mean last: {', '.join(f'{c:.4g}' for c in costs(record))}")
    print(f"{task.episodes} episodes this session; run record {args.out / RECORD}, episode log in {args.out}")
    return 0


def _emulate(args) -> int:
    """Run an emulated rig until Ctrl-C or SIGTERM; on the way out, one JSON line of what happened."""
    from sigmascope.hardware.emulator import EmulatorOptions, lockstep_ticks
    from sigmascope.hardware.link import DEVICE_PRIORITY, realtime_priority

    ticks = None if args.lockstep is None else lockstep_ticks(args.lockstep)  # ticks per control period
    options = EmulatorOptions(corrupt_rate=args.corrupt_rate, drop_rate=args.drop_rate, stall_at=args.stall_at,
                              stall_for=args.stall_for, unplug_at=args.unplug_at, reboot_at=args.reboot_at,
                              seed=args.seed, lockstep_ticks=ticks)
    with realtime_priority(args.realtime, DEVICE_PRIORITY):  # the emulator's threads and program inherit it
        if args.firmware:
            return _emulate_firmware(options)
        return _emulate_python(options)


def _emulate_python(options) -> int:
    from sigmascope.hardware.emulator import Emulator

    emulator = Emulator(options)
    path = emulator.start()
    try:
        print(f"emulated rig on {path}  (boot id {emulator.device.boot_id:08x}; Ctrl-C to stop)", flush=True)
        until_interrupted()
    except KeyboardInterrupt:
        return 0
    finally:
        emulator.stop()
        print(json.dumps({"events": emulator.events[:1000], "event_count": len(emulator.events),
                          "last_received_us": emulator.last_received_us, "zero_current_us": emulator.zero_current_us,
                          "device_time_us": emulator.now_us, "rejected_frames": emulator.receiver.rejected_total}),
              flush=True)


def _emulate_firmware(options) -> int:
    """The reference firmware behind a pseudo-terminal (``hardware.firmware_emulator``), until
    Ctrl-C or SIGTERM; its closing report in the Python emulator's keys, and its own."""
    from sigmascope.hardware.firmware_emulator import FirmwareEmulator

    emulator = FirmwareEmulator(options)
    path = emulator.start()  # builds the program first if this tree's build is not in the cache
    try:
        print(f"emulated rig on {path}  (the reference firmware, {emulator.program.name}; Ctrl-C to stop)", flush=True)
        until_interrupted()
    except KeyboardInterrupt:
        return 0
    finally:
        report = emulator.stop() or {}
        events = [list(event) for event in emulator.events]  # the relay's, the unplug and the watchdog, in order
        print(json.dumps({"events": events, "event_count": len(events), **report}), flush=True)


def _check(args) -> int:
    from sigmascope.hardware.check import check

    result = check(args.port, pings=args.pings)
    if args.json:
        print(json.dumps(result, indent=1))
        return 0 if result["sensors"]["sane"] else 1
    info, sensors, latency = result["info"], result["sensors"], result["round_trip_ms"]
    firmware = f"{info['firmware'] >> 8}.{info['firmware'] & 0xFF}"
    print(f"rig on {args.port}: protocol {info['protocol']}, firmware {firmware}, boot id {info['boot_id']:08x}")
    print(f"  encoder {info['counts_per_rev']} counts/rev, current limit {info['current_limit_ma']} mA, "
          f"tick {info['tick_rate_hz']} Hz, watchdog {info['watchdog_ms']} ms")
    print(f"  at rest: position {sensors['position']} counts, velocity {sensors['velocity']} counts/s, "
          f"current {sensors['measured_ma']} mA: {'ok' if sensors['sane'] else 'NOT SANE: ' + sensors['why']}")
    print(f"  round trip over {args.pings} pings: median {latency['median']:.2f} ms, p99 {latency['p99']:.2f} ms, "
          f"max {latency['max']:.2f} ms; {result['rejected_frames']} corrupt frames")
    if result["journal"] is not None:  # kept only when the check fails
        print(f"  the check's journal is in {result['journal']}")
    return 0 if sensors["sane"] else 1
