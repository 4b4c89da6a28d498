"""The host driver against the emulated rig on a pseudo-terminal: end to end at 100 and 500 Hz,
corrupted and lost frames, an unplugged cable, a reboot, and the host's safety rules. Every
test is bounded: the emulator stops with the test, and episodes are a few seconds at most.

No test asserts on the wall clock (how long a step took, how many answers came in time): on a
loaded machine those move, and benchmarks/rig_500hz.py --timings measures them instead. What
the tests check holds however slow the machine is: every step is accounted for, losses are
counted and make the episode invalid, the device does what it was told. A test that waits for
the device polls for what it waits for, with a generous bound.

Bounds on device time are checked on the virtual clock only (``lockstep_ticks``), where the
device's time moves only when the test or a CMD moves it, so they are exact on both emulators
however loaded the machine. On the wall clock the device's time is the machine's, and a loaded
machine runs the emulated device's ticks late (a rig's own board would not be): there the tests
check only what load cannot change (that the watchdog tripped, what happened before what), and
those whose subject is not the watchdog configure one no host stall trips.
"""

import contextlib
import json
import math
import os
import re
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np
import pytest
from needed_tools import require

from sigmascope.hardware import protocol as p
from sigmascope.hardware.driver import Journal, LinkLost, Refused, Rig, RigError, RigRebooted
from sigmascope.hardware.emulator import Emulator, EmulatorOptions

# The device's watchdog for the tests on the wall clock whose subject it is not: no stall of a
# loaded host trips it, so what they check does not depend on how loaded the machine is (with
# the default 50 ms, a host delayed by 50 ms would see its commands refused, latched).
PATIENT_WATCHDOG_MS = 30_000


@pytest.fixture
def emulated(request):
    """An in-process emulator (its state can be inspected) with the test's options."""
    options = getattr(request, "param", EmulatorOptions())
    with Emulator(options) as emulator:
        yield emulator


@pytest.fixture(params=["python", "firmware"])
def either(request):
    """The Python emulator in this process, or the reference C firmware in its own
    (``hardware.firmware_emulator``, built once per session into the session's cache), with
    the test's options; for driver tests that look at the device only through the line."""
    kind, options = (request.param, EmulatorOptions()) if isinstance(request.param, str) else request.param
    if kind == "firmware":
        _need_a_compiler()
        from sigmascope.hardware.firmware_emulator import FirmwareEmulator

        with FirmwareEmulator(options) as emulator:
            yield emulator
    else:
        with Emulator(options) as emulator:
            yield emulator


def on_both(options: EmulatorOptions):
    """Run the test against the Python emulator and the reference firmware, both with ``options``."""
    return pytest.mark.parametrize("either", [("python", options), ("firmware", options)], indirect=True,
                                   ids=["python", "firmware"])


def _need_a_compiler():
    require(shutil.which("gcc") is not None or shutil.which("cc") is not None, "a C compiler",
            "apt-get install gcc libc6-dev")


def _device_after_the_watchdog(either, watchdog_ms: int = 50) -> dict:
    """What the device did, once its watchdog (of ``watchdog_ms``) has tripped: ``events`` (the
    line's faults and the watchdog, with device times in us), ``last_received_us``,
    ``zero_current_us``. The Python emulator is polled; the firmware's process reports when it
    stops (after a tick, so a trip that is due has happened by then)."""
    if isinstance(either, Emulator):
        assert _eventually(lambda: any(event == "watchdog" for event, _ in either.events))
        assert either.device.applied_ma == 0 and not either.device.status & p.ARMED
        return {"events": list(either.events), "last_received_us": either.last_received_us,
                "zero_current_us": either.zero_current_us}
    if either.options.lockstep_ticks is None:
        # Not a bound: on the wall clock at least this much of the device's time passes before it
        # reports, however loaded the machine (on the virtual clock the test moved it).
        time.sleep((watchdog_ms + 50) / 1000)
    report = either.stop()
    return {"events": either.events, "last_received_us": report["last_received_us"],
            "zero_current_us": report["zero_current_us"]}


def _device_time_us(either) -> int:
    """The device's time now, on the virtual clock (the firmware's answer to moving it by 0)."""
    return either.now_us if isinstance(either, Emulator) else either.advance(0.0)


def _rig(emulator, tmp_path, **options) -> Rig:
    return Rig(emulator.path, tmp_path / "journal", **options)


def _eventually(condition, timeout: float = 10.0) -> bool:
    """Whether ``condition()`` became true within ``timeout`` s, polled: for an effect on the
    device's side, which comes as soon as the emulator's thread runs, later on a loaded machine."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


def _journal(tmp_path, event: str) -> list[dict]:
    lines = (tmp_path / "journal" / "samples.jsonl").read_text().splitlines()
    return [record for record in map(json.loads, lines) if record.get("event") == event]


@pytest.fixture
def emulator_process():
    """``sigmascope hardware emulate`` in its own process (as a user runs it: no GIL shared with
    the driver), stopped by SIGINT; yields (port, a function returning its closing report)."""
    started = []

    def start(*arguments):
        process = subprocess.Popen([sys.executable, "-m", "sigmascope", "hardware", "emulate", *arguments],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        started.append(process)
        line = process.stdout.readline()
        match = re.search(r"emulated rig on (\S+)", line)
        assert match, line + process.stderr.read()

        def report():
            process.send_signal(signal.SIGINT)
            out, _ = process.communicate(timeout=20)
            return json.loads(out.strip().splitlines()[-1])

        return match.group(1), report

    yield start
    for process in started:
        if process.poll() is None:
            process.kill()
            process.wait()


def test_an_episode_at_100_hz_acknowledges_every_command(either, tmp_path):
    with _rig(either, tmp_path, watchdog_ms=PATIENT_WATCHDOG_MS).session() as rig:
        info = rig.info
        assert (info.counts_per_rev, info.current_limit_ma, info.watchdog_ms) == (16384, 1000, 50)
        rig.zero()
        episode = rig.episode(lambda state: 300.0, steps=100, rate_hz=100)
    # Every step is accounted for. An answer that comes after its 10 ms deadline (on a loaded
    # machine) is counted missing and the episode invalid, as it must be; how often that happens
    # is benchmarks/rig_500hz.py's to measure.
    assert len(episode.position) + episode.missing == 100
    assert episode.valid == (episode.missing == 0) and episode.sequence_gaps == 0
    assert len(_journal(tmp_path, "missing sample")) == episode.missing
    assert set(episode.applied_ma[2:]) == {300}  # the device drives what was asked
    angles = episode.angles(info.counts_per_rev)
    # A constant torque tau from rest swings the arm out to the angle where the work done equals
    # the potential energy gained, tau phi = m g l (1 - cos phi), about 2 tau / (m g l) for small
    # angles; Coulomb friction c takes c from tau on the way (viscous friction, over half a
    # swing, a few per cent more): 0.3 A x 0.065 N m/A - 0.001 N m against m g l = 0.19 N m.
    from sigmascope.landscapes.mujoco.pendulum import RigParameters

    rig_model = RigParameters()
    torque = 0.3 * rig_model.torque_constant - rig_model.coulomb_friction
    assert np.max(np.abs(angles)) == pytest.approx(2 * torque / rig_model.mgl, rel=0.06)
    # A fixed rate, not as fast as possible: no step is sent before its deadline, so the k-th
    # recorded sample (of step k or a later one, if some went missing) was sent at k x 10 ms or
    # after. Being late is the machine's; the median interval is in the benchmark.
    sent = np.asarray(episode.host_time)
    assert np.all(sent >= np.arange(len(sent)) * 0.01 - 1e-6) and np.all(np.diff(sent) > 0)


@pytest.mark.parametrize("firmware", [[], ["--firmware"]], ids=["python", "firmware"])
def test_an_episode_at_500_hz_against_the_emulator_process(emulator_process, tmp_path, firmware):
    if firmware:
        _need_a_compiler()
    port, report = emulator_process(*firmware)
    with Rig(port, tmp_path / "journal", watchdog_ms=PATIENT_WATCHDOG_MS).session() as rig:
        rig.zero()
        episode = rig.episode(lambda state: 200.0, steps=500, rate_hz=500)
    closing = report()
    assert len(episode.position) + episode.missing == 500  # every step accounted for
    # How many answers come within their 2 ms, and how fast, depends on the machine (a loaded
    # 2-core VM has missed 10 % of them): benchmarks/rig_500hz.py measures it. A late answer is
    # still a whole frame: nothing is lost or corrupted on the line.
    assert episode.valid == (episode.missing == 0) and episode.sequence_gaps == 0
    assert episode.rejected_frames == 0 and closing["rejected_frames"] == 0
    assert len(episode.latency_s) == len(episode.position) and set(episode.applied_ma[2:]) <= {200}


@on_both(EmulatorOptions(corrupt_rate=0.01, seed=3))
def test_with_one_percent_of_bytes_corrupted_every_bad_frame_is_rejected_and_counted(either, tmp_path):
    with _rig(either, tmp_path, watchdog_ms=PATIENT_WATCHDOG_MS).session() as rig:
        rig.zero()
        episode = rig.episode(lambda state: 100.0, steps=200, rate_hz=100)
        rejected = rig.decoder.rejected_total
    corrupted = sum(1 for event, _ in either.events if event == "corrupted frame")
    assert corrupted > 5
    assert rejected == corrupted  # every corrupted frame, and only those
    assert episode.missing >= 1 and not episode.valid  # their samples are missing, and said so
    assert episode.rejected_frames > 0
    assert episode.sequence_gaps >= episode.rejected_frames - 1  # the last one's gap shows after the episode
    lines = (tmp_path / "journal" / "samples.jsonl").read_text().splitlines()
    assert sum('"missing sample"' in line for line in lines) == episode.missing


@on_both(EmulatorOptions(drop_rate=0.02, seed=1))
def test_a_lost_frame_makes_a_missing_sample_and_an_invalid_episode(either, tmp_path):
    with _rig(either, tmp_path, watchdog_ms=PATIENT_WATCHDOG_MS).session() as rig:
        episode = rig.episode(lambda state: 0.0, steps=150, rate_hz=100)
    dropped = sum(1 for event, _ in either.events if event == "dropped frame")
    assert dropped >= 1 and episode.missing >= 1 and not episode.valid
    assert episode.sequence_gaps >= 1  # the device's sequence numbers show the loss


def _assert_the_journal_is_whole(tmp_path) -> None:
    """The journal decodes whole, up to the last byte received."""
    records = Journal.read_bytes(tmp_path / "journal" / "bytes.log")
    received = b"".join(data for direction, _, data in records if direction == Journal.RECEIVED)
    decoder = p.Decoder()
    states = [m for m in decoder.feed(received) if m.kind == "STATE"]
    assert decoder.rejected_total == 0 and states  # whole frames, up to the last byte received
    assert received.endswith(b"\x00")


@on_both(EmulatorOptions(unplug_at=1.0, lockstep_ticks=10))
def test_an_unplug_stops_the_motor_within_the_watchdog_and_the_journal_survives(either, tmp_path):
    """On the virtual clock, in lock-step at 100 Hz (each CMD moves the device time 10 ms): the line
    goes dead at 1 s of device time, mid-episode, and the driver raises LinkLost. The device's
    time then passes only as the test moves it, so what the device reports is exact however
    loaded the machine: its watchdog stopped the motor at the first tick past 50 ms after the
    last CMD it received, on both emulators, and the current has been zero since."""
    rig = _rig(either, tmp_path, speed=math.inf)
    with pytest.raises(LinkLost, match="journal is in"):
        with rig.session():
            rig.episode(lambda state: 400.0, steps=300, rate_hz=100)
    either.advance(0.1)  # the device goes on after the unplug, its watchdog too
    device = _device_after_the_watchdog(either)
    last = device["last_received_us"]
    assert [at for event, at in device["events"] if event == "unplugged"] == [1_000_000]
    assert last == 990_000  # the 100th CMD, the last before the line went dead
    assert [at for event, at in device["events"] if event == "watchdog"] == [last + 51_000]  # 50 ms, then a tick
    assert device["zero_current_us"] == last + 51_000  # driven until the watchdog stopped it
    _assert_the_journal_is_whole(tmp_path)


@on_both(EmulatorOptions(unplug_at=1.0))
def test_an_unplug_in_real_time_is_stopped_by_the_watchdog(either, tmp_path):
    """The same unplug on the wall clock, where a loaded machine runs the device's ticks late (a
    rig's board would not be), so no bound on when is checked, only what no load can change:
    the watchdog stopped the motor (the device's own report), once, no sooner than its timeout
    after the last CMD received, and the current has been zero since; the journal is whole. (A
    watchdog of 300 ms: a host delayed by less cannot trip it before the unplug.)"""
    rig = _rig(either, tmp_path, watchdog_ms=300)
    with pytest.raises(LinkLost, match="journal is in"):
        with rig.session():
            rig.episode(lambda state: 400.0, steps=300, rate_hz=100)
    device = _device_after_the_watchdog(either, watchdog_ms=300)
    (unplugged,) = [at for event, at in device["events"] if event == "unplugged"]
    (watchdog,) = [at for event, at in device["events"] if event == "watchdog"]
    assert device["last_received_us"] < unplugged and watchdog - device["last_received_us"] > 300_000
    assert device["zero_current_us"] == watchdog  # the watchdog's tick zeroed the current
    _assert_the_journal_is_whole(tmp_path)


@on_both(EmulatorOptions(reboot_at=0.6))
def test_a_reboot_is_detected_by_its_boot_id(either, tmp_path):
    rig = _rig(either, tmp_path, watchdog_ms=PATIENT_WATCHDOG_MS)
    rig.connect()
    first = rig.info.boot_id
    rig.zero()
    episode = rig.episode(lambda state: 100.0, steps=100, rate_hz=100)  # the reboot disarms it midway
    assert not episode.valid and episode.aborted == "the rig refused CMD: not armed"
    if isinstance(either, Emulator):  # the firmware's process says so when it stops (below)
        assert any(event == "reboot" for event, _ in either.events)
    # It stopped at the step the rebooted device refused, and every step before it is accounted
    # for (how many ran before the reboot at 0.6 s of device time is the machine's speed).
    (refused,) = _journal(tmp_path, "refused")
    assert len(episode.position) + episode.missing == refused["step"] < 100
    with pytest.raises(RigRebooted, match="encoder zero is lost"):
        rig.reconnect()
    assert rig.info.boot_id != first and not rig.zeroed
    rig.close()
    rig.journal.close()
    if not isinstance(either, Emulator):
        assert either.stop()["reboots"] == 1


def test_the_host_clamps_to_the_smaller_limit_and_refuses_non_finite_commands(emulated, tmp_path):
    with _rig(emulated, tmp_path, current_limit_ma=600, watchdog_ms=PATIENT_WATCHDOG_MS).session() as rig:
        assert rig.limit_ma == 600 and emulated.device.limit_ma == 600
        assert rig.command(5000.0) == (600, None) and rig.command(-5000.0) == (-600, None)
        clamped = rig.episode(lambda state: 5000.0, steps=20, rate_hz=100)
        assert max(clamped.applied_ma) == 600
        calls = iter([100.0] * 5 + [math.nan])
        aborted = rig.episode(lambda state: next(calls), steps=20, rate_hz=100)
    assert aborted.aborted == "non-finite command nan" and not aborted.valid
    assert len(aborted.position) + aborted.missing == 5  # it stopped at the sixth step
    assert emulated.device.applied_ma == 0 and not emulated.device.status & p.ARMED


def test_leaving_a_session_by_an_exception_disarms_the_rig(either, tmp_path):
    # A watchdog far longer than any stall of a loaded machine: only the host's disarm can stop
    # the motor here, so the test sees that it did (with 50 ms the watchdog could do it instead).
    rig = _rig(either, tmp_path, watchdog_ms=PATIENT_WATCHDOG_MS)
    driven = []
    with pytest.raises(ZeroDivisionError):
        with rig.session():
            rig.arm()

            def driving() -> bool:  # the device's own answer: the current it drives
                driven.append(rig.request("CMD", current_ma=500))
                return driven[-1]["applied_ma"] == 500 and bool(driven[-1]["status"] & p.ARMED)

            assert _eventually(driving)  # the motor is driven
            raise ZeroDivisionError
    if isinstance(either, Emulator):
        assert not either.device.status & p.ARMED and either.device.applied_ma == 0
        assert not any(event == "watchdog" for event, _ in either.events)
    else:  # the firmware's report: the current went to zero after it was driven, and stayed there
        report = either.stop()
        assert report["zero_current_us"] is not None and report["zero_current_us"] > driven[-1].timestamp_us
        assert report["watchdog_us"] == []


def test_reset_damps_a_swing_to_rest(emulated, tmp_path):
    with _rig(emulated, tmp_path, watchdog_ms=PATIENT_WATCHDOG_MS).session() as rig:
        pump = rig.episode(lambda state: 900.0 if (state is None or state["velocity"] >= 0) else -900.0,
                           steps=150, rate_hz=100)
        assert np.max(np.abs(pump.angles(16384))) > 0.3  # it swings
        # A generous bound (a RigError past it): how long damping takes is in the benchmark.
        rig.reset(rest_time=0.3, timeout=30)
    assert abs(emulated.pendulum.omega) < 0.1  # damped, and still


def test_an_absent_port_is_a_clear_error(tmp_path):
    with pytest.raises(RigError, match="cannot open /dev/nonexistent-rig"):
        Rig("/dev/nonexistent-rig", tmp_path / "journal").open()


@pytest.mark.parametrize("firmware", [[], ["--firmware"]], ids=["python", "firmware"])
def test_hardware_check_from_the_command_line(emulator_process, firmware):
    if firmware:
        _need_a_compiler()
    port, report = emulator_process(*firmware)
    result = subprocess.run([sys.executable, "-m", "sigmascope", "hardware", "check", "--port", port, "--pings", "50",
                             "--json"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    checked = json.loads(result.stdout)
    assert checked["sensors"]["sane"] and checked["info"]["counts_per_rev"] == 16384
    trip = checked["round_trip_ms"]  # how fast is the machine's; the benchmark measures it
    assert 0 < trip["median"] <= trip["p99"] <= trip["max"] and checked["rejected_frames"] == 0
    report()
    missing = subprocess.run([sys.executable, "-m", "sigmascope", "hardware", "check", "--port", "/dev/no-rig-here"],
                             capture_output=True, text=True, timeout=60)
    assert missing.returncode == 2 and "cannot open /dev/no-rig-here" in missing.stderr
    assert "Traceback" not in missing.stderr


def _raw_exchange(path: str, data: bytes, until: str) -> list[p.Message]:
    """Write ``data`` to the rig on ``path`` as it is, and the messages it answers with, up to
    the first of kind ``until`` (polled, with a generous bound)."""
    import serial

    decoder, got = p.Decoder(), []
    with serial.Serial(path, 1_000_000, timeout=0.05) as line:
        line.write(data)
        deadline = time.monotonic() + 10
        while not any(m.kind == until for m in got) and time.monotonic() < deadline:
            got += decoder.feed(line.read(64))
    return got


@on_both(EmulatorOptions())
def test_a_frame_whose_length_is_wrong_is_refused_with_nack_bad_length(either):
    """A CMD with three bytes of fields under a good CRC is no corruption (corruption fails the
    CRC, which is checked first): the host sent it so. Both emulators refuse it by its seq with
    NACK 2, bad length; the same frame corrupted gets no answer (the next one, a PING, is
    answered first); both are counted as rejected."""
    payload = p.HEADER.pack(p.BY_NAME["CMD"].type_id, 0x1234, 0) + b"\x10\x00\x00"
    wrong_length = p.cobs_encode(payload + p.CRC.pack(p.crc16(payload))) + b"\x00"
    corrupted = p.cobs_encode(payload + p.CRC.pack(p.crc16(payload) ^ 0x0101)) + b"\x00"  # bits flipped
    with pytest.raises(p.ProtocolError, match="crc"):
        p.decode(corrupted[:-1])
    replies = _raw_exchange(either.path, corrupted + wrong_length + p.encode("PING", 0x1235, 0, token=7), until="PONG")
    assert [(m.kind, m.fields) for m in replies] == [
        ("NACK", {"rejected_seq": 0x1234, "reason": 2}), ("PONG", {"token": 7})]
    assert p.NACK_REASONS[2] == "bad length"
    if isinstance(either, Emulator):
        assert either.receiver.rejected == {"crc": 1, "length": 1}
    else:
        assert either.stop()["rejected_frames"] == 2


@pytest.fixture
def temp_dir(tmp_path, monkeypatch):
    """A temporary directory of the test's own, as tempfile's and a subprocess's."""
    folder = tmp_path / "tmp"
    folder.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(folder))
    monkeypatch.setenv("TMPDIR", str(folder))
    return folder


def test_a_check_that_passes_leaves_nothing_in_the_temporary_directory(emulated, temp_dir, capsys):
    from sigmascope import cli

    assert cli.main(["hardware", "check", "--port", emulated.path, "--pings", "5"]) == 0
    assert "journal" not in capsys.readouterr().out
    assert cli.main(["hardware", "check", "--port", emulated.path, "--pings", "5", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["journal"] is None
    assert cli.main(["hardware", "check", "--port", str(temp_dir / "no-rig-here")]) == 2  # nothing heard: nothing kept
    assert list(temp_dir.iterdir()) == []


@pytest.mark.parametrize("emulated", [EmulatorOptions(current_noise_ma=1e5)], indirect=True)
def test_a_check_that_fails_keeps_its_journal_and_says_where(emulated, temp_dir, capsys):
    """Sensors that are not sane (a current sensor of 100 A of noise): exit 1, and the journal
    of the check is kept, its folder named; the same with --json."""
    from sigmascope import cli

    assert cli.main(["hardware", "check", "--port", emulated.path, "--pings", "5"]) == 1
    out = capsys.readouterr().out
    assert "NOT SANE" in out
    (kept,) = temp_dir.iterdir()
    assert f"the check's journal is in {kept}" in out and (kept / "bytes.log").stat().st_size > 0
    assert cli.main(["hardware", "check", "--port", emulated.path, "--pings", "5", "--json"]) == 1
    journal = json.loads(capsys.readouterr().out)["journal"]
    assert journal is not None and sorted(map(str, temp_dir.iterdir())) == sorted([str(kept), journal])


def test_a_check_of_a_line_that_answers_garbage_keeps_its_journal_and_says_where(temp_dir):
    """A port whose other end answers every frame with bytes that are not a frame (a wrong baud
    rate looks so): the check fails with one line that names its journal, which holds them."""
    import threading

    from sigmascope.hardware.check import check
    from sigmascope.hardware.emulator import close, raw_pty

    master, slave, path = raw_pty()
    stop = threading.Event()

    def garbage():
        while not stop.is_set():
            if select.select([master], [], [], 0.01)[0]:
                with contextlib.suppress(OSError):
                    os.read(master, 4096)
                    os.write(master, b"\x55\xaa\x55\x00")

    answering = threading.Thread(target=garbage, daemon=True)
    answering.start()
    try:
        with pytest.raises(RigError, match="no answer to HELLO") as raised:
            check(path, pings=5)
    finally:
        stop.set()
        answering.join()
        close(master, slave)
    (kept,) = temp_dir.iterdir()
    assert str(raised.value).endswith(f"the check's journal is in {kept}")
    assert b"\x55\xaa" in b"".join(data for direction, _, data in Journal.read_bytes(kept / "bytes.log")
                                   if direction == Journal.RECEIVED)


@pytest.mark.parametrize(("arguments", "expected"), [
    (["emulate", "--stall-for", "-1"], "argument --stall-for: expected a finite number of seconds >= 0, got '-1'"),
    (["emulate", "--stall-at", "-0.5"], "argument --stall-at: expected a finite number of seconds >= 0"),
    (["emulate", "--unplug-at", "nan"], "argument --unplug-at: expected a finite number of seconds >= 0"),
    (["emulate", "--reboot-at", "inf"], "argument --reboot-at: expected a finite number of seconds >= 0"),
    (["emulate", "--seed", "-1"], "argument --seed: expected an integer seed in 0..4294967295"),
    (["emulate", "--seed", str(2**32)], "argument --seed: expected an integer seed in 0..4294967295"),
    (["emulate", "--lockstep", "-100"], "argument --lockstep: expected a finite rate in Hz > 0"),
    (["train", "--emulate", "--out", "x", "--rate", "0"], "argument --rate: expected a finite rate in Hz > 0"),
    (["train", "--emulate", "--out", "x", "--rate", "-100"], "argument --rate: expected a finite rate in Hz > 0"),
    (["train", "--emulate", "--out", "x", "--rate", "inf"], "argument --rate: expected a finite rate in Hz > 0"),
    (["train", "--emulate", "--out", "x", "--seed", "-3"], "argument --seed: expected an integer seed"),
])
def test_a_negative_or_non_finite_value_of_a_hardware_flag_is_refused_in_one_line(arguments, expected, capsys):
    from sigmascope import cli

    with pytest.raises(SystemExit) as raised:
        cli.build_parser(only="hardware").parse_args(["hardware", *arguments])
    assert raised.value.code == 2
    error = capsys.readouterr().err
    assert expected in error and "Traceback" not in error
    assert error.strip().splitlines()[-1].startswith("sigmascope: error: argument --")


@pytest.mark.parametrize("emulated", [EmulatorOptions(lockstep_ticks=10)], indirect=True)
def test_a_watchdog_tripped_by_a_host_stall_is_cleared_and_the_episode_run_again(emulated, tmp_path):
    """On the virtual clock, in lock-step at 100 Hz: the host stalls while armed for 60 ms of
    device time; the watchdog trips, and the training task's episode clears it once and runs,
    every step answered, so it runs once and costs what hanging at rest costs."""
    from sigmascope.hardware.rig import RigTask
    from sigmascope.landscapes.mujoco import pendulum
    from sigmascope.landscapes.mujoco.policy import Policy

    with _rig(emulated, tmp_path, speed=math.inf).session() as rig:
        rig.zero()
        rig.arm()
        emulated.advance(0.060)  # the host stalls while armed, until the device's watchdog trips and latches
        assert emulated.device.status & p.WATCHDOG and not emulated.device.status & p.ARMED
        policy = Policy.mlp(2 * pendulum.HISTORY, pendulum.HIDDEN, 1, squash=True)
        task = RigTask(rig, policy, steps=20, rest_time=0.1)
        cost = task.cost(policy.initial(seed=0))
    assert cost == pytest.approx(20 * pendulum.RigParameters().mgl ** 2, rel=0.02)  # hanging, 20 steps
    # The refused start is cleared once and not counted as an episode; in lock-step no answer is
    # late, so no episode is repeated.
    assert len(_journal(tmp_path, "watchdog latched; cleared")) == 1
    assert task.episodes == 1 and not _journal(tmp_path, "episode repeated")


@on_both(EmulatorOptions(lockstep_ticks=0))
def test_on_the_virtual_clock_the_watchdog_trips_at_the_first_tick_past_its_timeout(either, tmp_path):
    """The device time moves only as the test moves it: armed at t0 with a 50 ms watchdog, the
    device is still armed at t0 + 50 ms (its ticks up to then have run, and 50 ms is not more
    than 50 ms), and the tick at t0 + 51 ms trips it: the event is at exactly that time, the
    current is zero and the latch refuses the next CMD. (ZERO answers with the status and
    leaves the arming alone.)"""
    with _rig(either, tmp_path).session() as rig:
        armed_at = rig.request("ARM").timestamp_us
        either.advance(0.050)
        state = rig.request("ZERO")
        assert state["status"] & p.ARMED and not state["status"] & p.WATCHDOG
        either.advance(0.001)
        state = rig.request("ZERO")
        assert state["status"] & p.WATCHDOG and not state["status"] & p.ARMED and state["applied_ma"] == 0
        with pytest.raises(Refused, match="watchdog latched"):
            rig.request("CMD", current_ma=100)
    device = _device_after_the_watchdog(either)
    assert [at for event, at in device["events"] if event == "watchdog"] == [armed_at + 51_000]


def test_in_lock_step_every_command_is_answered_in_order_ten_ticks_apart(tmp_path):
    """Lock-step at 100 Hz, as fast as the round trips go, on the Python emulator and on the
    firmware: every one of 300 CMDs is answered, in order (no sequence gap), each STATE exactly
    one control period (10 ms of device time) after the one before; the two emulators give the
    same encoder positions, step for step (the same physics, in Python and in C), and the reset
    after the episode ends at rest on both."""
    from sigmascope.hardware.firmware_emulator import FirmwareEmulator

    _need_a_compiler()
    episodes, rests = [], []
    for kind, make in (("python", Emulator), ("firmware", FirmwareEmulator)):
        with make(EmulatorOptions(lockstep_ticks=10)) as emulated, \
                _rig(emulated, tmp_path / kind, speed=math.inf).session() as rig:
            rig.zero()
            episodes.append(rig.episode(lambda state: 300.0 if state is None or state["velocity"] >= 0 else -300.0,
                                        steps=300, rate_hz=100))
            rests.append(rig.reset(rest_time=0.3, timeout=60))
    for episode in episodes:
        assert episode.valid and episode.missing == 0 and episode.sequence_gaps == 0 and episode.missed_deadlines == 0
        assert len(episode.position) == 300 and set(np.diff(episode.device_time_us)) == {10_000}
        assert np.max(np.abs(episode.angles(16384))) > 0.3  # it pumped a swing
    python, firmware = episodes
    assert python.position == firmware.position and python.applied_ma == firmware.applied_ma
    assert rests[0] == rests[1]  # the same device seconds to rest


@on_both(EmulatorOptions(stall_at=0.5, stall_for=0.2, lockstep_ticks=10))
def test_a_stalled_firmware_trips_its_watchdog_and_the_episode_says_so(either, tmp_path):
    """On the virtual clock, in lock-step at 100 Hz: the firmware stops reading for 200 ms of
    device time from 0.5 s, after the 50th CMD. The 51st goes unanswered, and is counted missing;
    then, while the host goes on, the test moves the device's time through the stall: the
    watchdog stops the motor at the first tick past 50 ms after the last CMD read, exactly, on
    both emulators, and once the firmware reads again its refusals (latched) end the episode,
    invalid, at the step that was sent then."""
    def controller(state):
        steps.append(state)
        if len(steps) == 52:  # step 51: step 50's CMD waits in the stalled line
            assert _eventually(lambda: _device_time_us(either) >= 500_000)  # the device is in the stall
            either.advance(0.2)
        return 200.0

    steps = []
    with _rig(either, tmp_path, speed=math.inf).session() as rig:
        episode = rig.episode(controller, steps=150, rate_hz=100)
    watchdog = [at for event, at in _device_after_the_watchdog(either)["events"] if event == "watchdog"]
    assert watchdog == [490_000 + 51_000]  # the 50th CMD's time, 50 ms, and a tick
    assert episode.aborted == "the rig refused CMD: watchdog latched" and not episode.valid
    (refused,) = _journal(tmp_path, "refused")
    assert refused["step"] == 51 and episode.missing >= 1 and len(episode.position) + episode.missing == 51
    assert len(_journal(tmp_path, "missing sample")) == episode.missing


@on_both(EmulatorOptions(stall_at=0.5, stall_for=0.5))
def test_a_stall_in_real_time_trips_the_watchdog_and_the_episode_says_so(either, tmp_path):
    """The same on the wall clock, where no bound on when is checked (a loaded machine runs the
    device's ticks late): the firmware stops reading for 500 ms; its watchdog (300 ms: a host
    delayed by less cannot trip it before the stall) stops the motor, once; the unanswered steps
    are missing, and the refusals that come once the firmware reads again end the episode."""
    with _rig(either, tmp_path, watchdog_ms=300, link_timeout=10.0).session() as rig:  # silent for the stall
        episode = rig.episode(lambda state: 200.0, steps=200, rate_hz=100)
    watchdog = [at for event, at in _device_after_the_watchdog(either, watchdog_ms=300)["events"]
                if event == "watchdog"]
    assert len(watchdog) == 1 and watchdog[0] > 0.5e6  # (no CMD came through since the stall began)
    assert episode.aborted == "the rig refused CMD: watchdog latched" and not episode.valid
    # How many CMDs the host sent during the stall is its speed; every step up to the refusal
    # is accounted for.
    (refused,) = _journal(tmp_path, "refused")
    assert episode.missing >= 1 and len(episode.position) + episode.missing == refused["step"]
    assert len(_journal(tmp_path, "missing sample")) == episode.missing


def test_realtime_runs_the_reader_and_the_steps_under_sched_fifo_and_gives_the_policy_back(emulated, tmp_path):
    import os
    import threading

    from sigmascope.hardware.link import REALTIME_PRIORITY

    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except PermissionError:  # not root and no rtprio limit: the refusal must be a clear RigError
        with pytest.raises(RigError, match="rtprio"):
            _rig(emulated, tmp_path, realtime=True).open()
        return
    seen = []

    def controller(state):
        seen.append((os.sched_getscheduler(0), os.sched_getparam(0).sched_priority))
        return 100.0

    with _rig(emulated, tmp_path, realtime=True, watchdog_ms=PATIENT_WATCHDOG_MS).session() as rig:
        reader = next(t for t in threading.enumerate() if t.name == "rig-reader")
        assert os.sched_getscheduler(reader.native_id) == os.SCHED_FIFO
        assert os.sched_getscheduler(0) == os.SCHED_OTHER  # the caller's own thread only during episodes
        episode = rig.episode(controller, steps=20, rate_hz=100)
        assert os.sched_getscheduler(0) == os.SCHED_OTHER
    assert len(episode.position) + episode.missing == 20
    assert set(seen) == {(os.SCHED_FIFO, REALTIME_PRIORITY)}
