"""Install size and time: the core install against the full one, and against the install of an
earlier commit (before the light core, ``pip install .`` was everything).

Each install is a fresh virtual environment in a temporary folder, made with this machine's
``python3 -m venv`` and ``pip install <source><extras>``, from pip's cache of wheels (run each
install once beforehand, or pass ``--warm``, so downloads are not what is timed). Measured per
install: the size of the environment's site-packages (MiB, as ``du`` counts: the files' blocks,
``.pyc`` files included), the number of distributions in it (pip, setuptools excluded), and the
wall time of ``pip install``. Sizes do not move between repetitions; the times do, so the script
prints each repetition, the medians and the ratios to the reference install.

    .venv/bin/python benchmarks/install_size.py --reference 4ba0962 --repeats 3
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BOOTSTRAP = {"pip", "setuptools"}  # what venv itself puts there, in every environment


def source_of(ref: str | None, scratch: Path) -> Path:
    """The working tree (None) or a clean copy of commit ``ref``."""
    if ref is None:
        return ROOT
    folder = scratch / f"source-{ref}"
    folder.mkdir()
    archive = subprocess.run(["git", "archive", ref], cwd=ROOT, capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(folder)], input=archive, check=True)
    return folder


def install(source: Path, extras: str, scratch: Path) -> dict:
    venv = Path(tempfile.mkdtemp(dir=scratch, prefix="venv-"))
    subprocess.run(["python3", "-m", "venv", str(venv)], check=True)
    python = venv / "bin" / "python"
    began = time.perf_counter()
    subprocess.run([str(python), "-m", "pip", "install", "-q", f"{source}{extras}"], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    seconds = time.perf_counter() - began
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          capture_output=True, text=True, check=True).stdout.strip()
    listed = json.loads(subprocess.run([str(python), "-m", "pip", "list", "--format", "json"],
                                       capture_output=True, text=True, check=True).stdout)
    bootstrap_mib = 0.0
    for entry in Path(site).iterdir():  # pip and setuptools come with every venv: not the install's
        if entry.name.split("-")[0] in BOOTSTRAP or entry.name in ("_distutils_hack", "pkg_resources",
                                                                   "distutils-precedence.pth"):
            bootstrap_mib += _mib(entry)
    size = _mib(Path(site)) - bootstrap_mib
    subprocess.run(["rm", "-rf", str(venv)], check=True)
    return {"mib": size, "distributions": sum(p["name"].lower() not in BOOTSTRAP for p in listed), "seconds": seconds}


def _mib(path: Path) -> float:
    out = subprocess.run(["du", "-sk", str(path)], capture_output=True, text=True, check=True).stdout
    return int(out.split()[0]) / 1024


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", default="4ba0962", help="the earlier commit to install (its plain install)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--warm", action="store_true", help="install each once first, untimed (fills pip's cache)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="sigmascope-install-") as scratch_name:
        scratch = Path(scratch_name)
        installs = {
            f"{args.reference}: pip install .": (source_of(args.reference, scratch), ""),
            "core: pip install .": (ROOT, ""),
            "full: pip install '.[all]'": (ROOT, "[all]"),
        }
        if args.warm:
            for source, extras in installs.values():
                install(source, extras, scratch)
        results: dict[str, list[dict]] = {name: [] for name in installs}
        for repeat in range(args.repeats):  # the installs take turns, so load hurts all alike
            for name, (source, extras) in installs.items():
                result = install(source, extras, scratch)
                results[name].append(result)
                print(f"repeat {repeat + 1}: {name:40s} {result['mib']:7.0f} MiB  {result['distributions']:3d} "
                      f"distributions  {result['seconds']:6.1f} s", flush=True)
    reference = next(iter(results))
    ref_mib = statistics.median(r["mib"] for r in results[reference])
    ref_s = statistics.median(r["seconds"] for r in results[reference])
    print(f"\n{'install':40s} {'MiB':>7s} {'dists':>5s} {'median s':>8s} {'size ratio':>10s} {'time ratio':>10s}")
    for name, runs in results.items():
        mib = statistics.median(r["mib"] for r in runs)
        seconds = statistics.median(r["seconds"] for r in runs)
        print(f"{name:40s} {mib:7.0f} {runs[0]['distributions']:5d} {seconds:8.1f} {mib / ref_mib:10.2f} "
              f"{seconds / ref_s:10.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
