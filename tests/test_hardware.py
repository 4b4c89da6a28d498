"""The host driver against the emulated rig on a pseudo-terminal: end to end at 100 and 500 Hz,
corrupted and lost frames, an unplugged cable, a reboot, and the host's safety rules. Every
test is bounded: the emulator stops with the test, and episodes are a few seconds at most."""

import json
import math
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from sigmascope.hardware import protocol as p
from sigmascope.hardware.driver import Journal, LinkLost, Rig, RigError, RigRebooted
from sigmascope.hardware.emulator import Emulator, EmulatorOptions


@pytest.fixture
def emulated(request):
    """An in-process emulator (its state can be inspected) with the test's options."""
    options = getattr(request, "param", EmulatorOptions())
    with Emulator(options) as emulator:
        yield emulator


def _rig(emulator, tmp_path, **options) -> Rig:
    return Rig(emulator.path, tmp_path / "journal", **options)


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


def test_an_episode_at_100_hz_acknowledges_every_command(emulated, tmp_path):
    with _rig(emulated, tmp_path).session() as rig:
        info = rig.info
        assert (info.counts_per_rev, info.current_limit_ma, info.watchdog_ms) == (16384, 1000, 50)
        rig.zero()
        episode = rig.episode(lambda state: 300.0, steps=100, rate_hz=100)
    # Every step is accounted for; on a loaded 2-core machine one answer in a hundred may come
    # after its 10 ms deadline (it is then counted missing and the episode invalid, as it must be).
    assert len(episode.position) + episode.missing == 100 and episode.missing <= 1, episode.missing
    assert episode.valid == (episode.missing == 0) and episode.sequence_gaps == 0
    assert set(episode.applied_ma[2:]) == {300}  # the device drives what was asked
    angles = episode.angles(info.counts_per_rev)
    # 0.3 A x 0.065 N m/A = 0.0195 N m against m g l = 0.19 N m: the arm leans, about 0.1 rad.
    assert 0.02 < np.max(np.abs(angles)) < 0.3
    # A fixed rate, not as fast as possible: steps 10 ms apart, the episode about 1 s long. (Not
    # every interval: a step sent late on a loaded VM is followed by a short one, as a clean CI
    # run showed.)
    intervals = np.diff(episode.host_time)
    assert 0.009 < np.median(intervals) < 0.011
    assert episode.host_time[-1] - episode.host_time[0] > 0.9


def test_an_episode_at_500_hz_against_the_emulator_process(emulator_process, tmp_path):
    port, report = emulator_process()
    with Rig(port, tmp_path / "journal").session() as rig:
        rig.zero()
        episode = rig.episode(lambda state: 200.0, steps=500, rate_hz=500)
    closing = report()
    assert len(episode.position) + episode.missing == 500  # every step accounted for
    # Most steps arrive in time, but not all: a loaded 2-core VM has missed 10 % of 500 Hz deadlines
    # (a clean CI run, 50 of 500); the loss rate is measured in benchmarks/rig_500hz.py, not here.
    assert len(episode.position) >= 400, episode.missing
    assert episode.valid == (episode.missing == 0 and episode.sequence_gaps == 0)
    assert np.median(episode.latency_s) < 0.002 and closing["rejected_frames"] == 0


@pytest.mark.parametrize("emulated", [EmulatorOptions(corrupt_rate=0.01, seed=3)], indirect=True)
def test_with_one_percent_of_bytes_corrupted_every_bad_frame_is_rejected_and_counted(emulated, tmp_path):
    with _rig(emulated, tmp_path).session() as rig:
        rig.zero()
        episode = rig.episode(lambda state: 100.0, steps=200, rate_hz=100)
        rejected = rig.decoder.rejected_total
    corrupted = sum(1 for event, _ in emulated.events if event == "corrupted frame")
    assert corrupted > 5
    assert rejected == corrupted  # every corrupted frame, and only those
    assert episode.missing >= 1 and not episode.valid  # their samples are missing, and said so
    assert episode.rejected_frames > 0
    assert episode.sequence_gaps >= episode.rejected_frames - 1  # the last one's gap shows after the episode
    lines = (tmp_path / "journal" / "samples.jsonl").read_text().splitlines()
    assert sum('"missing sample"' in line for line in lines) == episode.missing


@pytest.mark.parametrize("emulated", [EmulatorOptions(drop_rate=0.02, seed=1)], indirect=True)
def test_a_lost_frame_makes_a_missing_sample_and_an_invalid_episode(emulated, tmp_path):
    with _rig(emulated, tmp_path).session() as rig:
        episode = rig.episode(lambda state: 0.0, steps=150, rate_hz=100)
    dropped = sum(1 for event, _ in emulated.events if event == "dropped frame")
    assert dropped >= 1 and episode.missing >= 1 and not episode.valid
    assert episode.sequence_gaps >= 1  # the device's sequence numbers show the loss


@pytest.mark.parametrize("emulated", [EmulatorOptions(unplug_at=1.0)], indirect=True)
def test_an_unplug_stops_the_motor_within_the_watchdog_and_the_journal_survives(emulated, tmp_path):
    rig = _rig(emulated, tmp_path)
    with pytest.raises(LinkLost, match="journal is in"):
        with rig.session():
            rig.episode(lambda state: 400.0, steps=300, rate_hz=100)
    time.sleep(0.2)  # device time goes on after the unplug
    watchdog = [at for event, at in emulated.events if event == "watchdog"]
    assert watchdog and emulated.last_received_us is not None
    assert 0 < watchdog[0] - emulated.last_received_us <= 51_000  # 50 ms of device time, one tick's rounding
    assert emulated.device.applied_ma == 0 and not emulated.device.status & p.ARMED
    records = Journal.read_bytes(tmp_path / "journal" / "bytes.log")
    received = b"".join(data for direction, _, data in records if direction == Journal.RECEIVED)
    decoder = p.Decoder()
    states = [m for m in decoder.feed(received) if m.kind == "STATE"]
    assert decoder.rejected_total == 0 and states  # whole frames, up to the last byte received
    assert received.endswith(b"\x00")


@pytest.mark.parametrize("emulated", [EmulatorOptions(reboot_at=0.6)], indirect=True)
def test_a_reboot_is_detected_by_its_boot_id(emulated, tmp_path):
    rig = _rig(emulated, tmp_path)
    rig.connect()
    first = rig.info.boot_id
    rig.zero()
    episode = rig.episode(lambda state: 100.0, steps=100, rate_hz=100)  # the reboot disarms it midway
    assert not episode.valid and episode.aborted == "the rig refused CMD: not armed"
    assert 40 <= len(episode.position) <= 70  # up to the reboot at 0.6 s
    with pytest.raises(RigRebooted, match="encoder zero is lost"):
        rig.reconnect()
    assert rig.info.boot_id != first and not rig.zeroed
    rig.close()
    rig.journal.close()


def test_the_host_clamps_to_the_smaller_limit_and_refuses_non_finite_commands(emulated, tmp_path):
    with _rig(emulated, tmp_path, current_limit_ma=600).session() as rig:
        assert rig.limit_ma == 600 and emulated.device.limit_ma == 600
        assert rig.command(5000.0) == (600, None) and rig.command(-5000.0) == (-600, None)
        clamped = rig.episode(lambda state: 5000.0, steps=20, rate_hz=100)
        assert max(clamped.applied_ma) == 600
        calls = iter([100.0] * 5 + [math.nan])
        aborted = rig.episode(lambda state: next(calls), steps=20, rate_hz=100)
    assert aborted.aborted == "non-finite command nan" and not aborted.valid
    assert len(aborted.position) + aborted.missing == 5  # it stopped at the sixth step
    assert emulated.device.applied_ma == 0 and not emulated.device.status & p.ARMED


def test_leaving_a_session_by_an_exception_disarms_the_rig(emulated, tmp_path):
    rig = _rig(emulated, tmp_path)
    with pytest.raises(ZeroDivisionError):
        with rig.session():
            rig.arm()
            rig.send("CMD", current_ma=500)
            time.sleep(0.01)
            assert emulated.device.status & p.ARMED
            1 / 0
    assert not emulated.device.status & p.ARMED and emulated.device.applied_ma == 0


def test_reset_damps_a_swing_to_rest(emulated, tmp_path):
    with _rig(emulated, tmp_path).session() as rig:
        pump = rig.episode(lambda state: 900.0 if (state is None or state["velocity"] >= 0) else -900.0,
                           steps=150, rate_hz=100)
        assert np.max(np.abs(pump.angles(16384))) > 0.3  # it swings
        seconds = rig.reset(rest_time=0.3, timeout=15)
    assert seconds < 15 and abs(emulated.pendulum.omega) < 0.1


def test_an_absent_port_is_a_clear_error(tmp_path):
    with pytest.raises(RigError, match="cannot open /dev/nonexistent-rig"):
        Rig("/dev/nonexistent-rig", tmp_path / "journal").open()


def test_hardware_check_from_the_command_line(emulator_process):
    port, report = emulator_process()
    result = subprocess.run([sys.executable, "-m", "sigmascope", "hardware", "check", "--port", port, "--pings", "50",
                             "--json"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    checked = json.loads(result.stdout)
    assert checked["sensors"]["sane"] and checked["info"]["counts_per_rev"] == 16384
    assert 0 < checked["round_trip_ms"]["median"] < 5
    report()
    missing = subprocess.run([sys.executable, "-m", "sigmascope", "hardware", "check", "--port", "/dev/no-rig-here"],
                             capture_output=True, text=True, timeout=60)
    assert missing.returncode == 2 and "cannot open /dev/no-rig-here" in missing.stderr
    assert "Traceback" not in missing.stderr


def test_a_watchdog_tripped_by_a_host_stall_is_cleared_and_the_episode_run_again(emulated, tmp_path):
    from sigmascope.hardware.rig import RigTask
    from sigmascope.landscapes.mujoco import pendulum
    from sigmascope.landscapes.mujoco.policy import Policy

    with _rig(emulated, tmp_path).session() as rig:
        rig.zero()
        rig.arm()
        time.sleep(0.15)  # the host stalls while armed: the device's watchdog trips and latches
        assert emulated.device.status & p.WATCHDOG and not emulated.device.status & p.ARMED
        policy = Policy.mlp(2 * pendulum.HISTORY, pendulum.HIDDEN, 1, squash=True)
        task = RigTask(rig, policy, steps=20, rest_time=0.1)
        cost = task.cost(policy.initial(seed=0))
    assert cost == pytest.approx(20 * pendulum.RigParameters().mgl ** 2, rel=0.02)  # hanging, 20 steps
    assert task.episodes == 1
    assert '"watchdog latched; cleared"' in (tmp_path / "journal" / "samples.jsonl").read_text()


@pytest.mark.parametrize("emulated", [EmulatorOptions(stall_at=0.5, stall_for=0.2)], indirect=True)
def test_a_stalled_firmware_trips_its_watchdog_and_the_episode_says_so(emulated, tmp_path):
    """The firmware stops reading for 200 ms mid-episode: no CMD reaches it, so its watchdog
    stops the motor after 50 ms; the host counts the unanswered steps as missing, and once the
    firmware reads again its refusals (latched) end the episode, invalid."""
    with _rig(emulated, tmp_path).session() as rig:
        episode = rig.episode(lambda state: 200.0, steps=150, rate_hz=100)
    watchdog = [at for event, at in emulated.events if event == "watchdog"]
    assert watchdog and 0.5e6 < watchdog[0] <= 0.5e6 + 61_000  # 50 ms after the last CMD before the stall
    assert episode.missing >= 10 and not episode.valid
    assert episode.aborted == "the rig refused CMD: watchdog latched"
