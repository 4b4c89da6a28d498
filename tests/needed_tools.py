"""What tests that need outside tools share: where Chromium and playwright-core are, and the rule
that a missing tool fails the test in CI and skips it, loudly, only outside CI."""

import os
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
CHROMIUM = os.environ.get("CHROMIUM", "/usr/bin/chromium")


def require(ready: bool, what: str, remedy: str) -> None:
    """Fail in CI when ``what`` is missing; outside CI, skip loudly."""
    if ready:
        return
    if not os.environ.get("CI"):  # outside CI only
        pytest.skip(f"SKIPPED LOUDLY: {what} is missing ({remedy}); in CI this test fails")
    pytest.fail(f"{what} is missing in CI: {remedy} (.ci/run must install it)")


def require_playwright() -> None:
    """node, playwright-core (package-lock.json) and the system's Chromium."""
    require(shutil.which("node") is not None, "node", "apt-get install nodejs")
    require((ROOT / "node_modules" / "playwright-core").is_dir(), "playwright-core", "npm ci")
    require(Path(CHROMIUM).exists(), "Chromium", "apt-get install chromium")


def require_module(name: str, extra: str) -> None:
    """A peer package the test compares against (evosax): failing in CI, skipped loudly outside."""
    import importlib.util

    require(importlib.util.find_spec(name) is not None, name, f"pip install -e '.[{extra}]'")
