"""The reference firmware's protocol core and device logic (hardware/firmware/, C99), compiled with
gcc and run on this machine against the same test vectors as the Python side; and its build as
the firmware emulator (``hardware.firmware_emulator``)."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from needed_tools import require

from sigmascope.hardware import firmware_emulator
from sigmascope.hardware.driver import Rig, RigError

FIRMWARE = Path(__file__).resolve().parent.parent / "hardware" / "firmware"
FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic"]


def gcc() -> str:
    found = shutil.which("gcc")
    require(found is not None, "gcc", "apt-get install gcc libc6-dev")
    return found


def test_the_firmware_passes_its_unit_tests_on_the_shared_vectors(tmp_path):
    binary = tmp_path / "test_protocol"
    build = subprocess.run([gcc(), *FLAGS, "protocol.c", "device.c", "test_protocol.c", "-o", str(binary)],
                           cwd=FIRMWARE, capture_output=True, text=True, timeout=120)
    assert build.returncode == 0, build.stderr
    result = subprocess.run([str(binary), str(FIRMWARE.parent / "test_vectors.txt")], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stdout
    checks = int(result.stdout.split()[1])
    assert result.stdout.startswith("ok") and checks >= 80, result.stdout


def test_the_board_example_compiles_against_the_headers(tmp_path):
    build = subprocess.run([gcc(), *FLAGS, "-c", "main_example.c", "-o", str(tmp_path / "main.o")], cwd=FIRMWARE,
                           capture_output=True, text=True, timeout=120)
    assert build.returncode == 0, build.stderr
    # The host port of the board's functions, without a warning either.
    host = subprocess.run([gcc(), *firmware_emulator.HOST_FLAGS, "-Werror", "-c", "host_hal.c", "-o",
                           str(tmp_path / "host.o")], cwd=FIRMWARE, capture_output=True, text=True, timeout=120)
    assert host.returncode == 0, host.stderr


def test_a_wrong_vector_fails_the_firmware_tests(tmp_path):
    """The C tests can fail: a vector changed by one bit is reported, and the exit code says so."""
    binary = tmp_path / "test_protocol"
    subprocess.run([gcc(), *FLAGS, "protocol.c", "device.c", "test_protocol.c", "-o", str(binary)], cwd=FIRMWARE,
                   check=True, timeout=120)
    vectors = (FIRMWARE.parent / "test_vectors.txt").read_text().replace("313233343536373839 29b1",
                                                                         "313233343536373839 29b0")
    (tmp_path / "wrong.txt").write_text(vectors)
    result = subprocess.run([str(binary), str(tmp_path / "wrong.txt")], capture_output=True, text=True, timeout=60)
    assert result.returncode == 1 and "crc of 313233343536373839" in result.stdout


def test_the_firmware_emulator_is_built_once_and_again_when_a_source_changes(tmp_path, monkeypatch):
    """``firmware_emulator.build``: the same tree gives the cached program (not rebuilt); an
    edited source gives a new one; the program it builds runs the board's main loop behind a
    pseudo-terminal and answers HELLO with the firmware's version."""
    gcc()
    tree = tmp_path / "firmware"
    shutil.copytree(FIRMWARE, tree)
    monkeypatch.setattr(firmware_emulator, "FIRMWARE", tree)
    first = firmware_emulator.build(tmp_path / "cache")
    built_at = first.stat().st_mtime_ns
    assert firmware_emulator.build(tmp_path / "cache") == first and first.stat().st_mtime_ns == built_at
    with (tree / "host_hal.c").open("a") as source:
        source.write("\n/* an edit */\n")
    second = firmware_emulator.build(tmp_path / "cache")
    assert second != first and second.exists()
    with firmware_emulator.FirmwareEmulator(program=second) as emulator, \
            Rig(emulator.path, tmp_path / "journal").session() as rig:
        assert rig.info.firmware == 0x0100 and rig.info.tick_rate_hz == 1000
    assert emulator.report["rejected_frames"] == 0 and emulator.report["device_time_us"] > 0


def test_without_a_compiler_the_firmware_emulator_says_what_to_install(tmp_path, monkeypatch):
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))  # no compiler on it
    with pytest.raises(RigError, match="no C compiler was found.*apt-get install gcc"):
        firmware_emulator.build(tmp_path / "cache")
    done = subprocess.run([sys.executable, "-m", "sigmascope", "hardware", "emulate", "--firmware"],
                          capture_output=True, text=True, timeout=120,
                          env={**os.environ, "SIGMASCOPE_CACHE_DIR": str(tmp_path / "empty")})
    assert done.returncode == 2 and "no C compiler was found" in done.stderr and "Traceback" not in done.stderr
