"""What the browser tests share: where Chromium and playwright-core are, and the rule that a
missing tool fails the test in CI and skips it, loudly, elsewhere."""

import os
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
CHROMIUM = os.environ.get("CHROMIUM", "/usr/bin/chromium")


def require(ready: bool, what: str, remedy: str) -> None:
    """Browser tests fail in CI when their tools are missing; elsewhere they skip, loudly."""
    in_ci = bool(os.environ.get("CI"))
    if not ready and in_ci:
        pytest.fail(f"{what} is missing in CI: {remedy} (.ci/run must install it)")
    if not ready and not in_ci:
        pytest.skip(f"SKIPPED LOUDLY: {what} is missing ({remedy}); in CI this test fails")


def require_playwright() -> None:
    """node, playwright-core (package-lock.json) and the system's Chromium."""
    require(shutil.which("node") is not None, "node", "apt-get install nodejs")
    require((ROOT / "node_modules" / "playwright-core").is_dir(), "playwright-core", "npm ci")
    require(Path(CHROMIUM).exists(), "Chromium", "apt-get install chromium")
