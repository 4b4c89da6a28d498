"""The reference firmware's protocol core and device logic (hardware/firmware/, C99), compiled with
gcc and run on this machine against the same test vectors as the Python side."""

import shutil
import subprocess
from pathlib import Path

from needed_tools import require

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
