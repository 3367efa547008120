"""Under CI a skip fails the run unless its reason is about the machine (tests/ci_policy.py)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parent


def _run(tmp_path: Path, ci: bool) -> str:
    (tmp_path / "conftest.py").write_text(
        f"import sys\nsys.path.insert(0, {str(TESTS)!r})\n"
        "from ci_policy import pytest_runtest_makereport  # noqa\n"
    )
    (tmp_path / "test_x.py").write_text(
        "import pytest\n"
        "def test_missing():\n    pytest.skip('torch is not installed')\n"
        "def test_machine():\n    pytest.skip('machine: needs a GPU')\n"
        "def test_ok():\n    pass\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    if ci:
        env["CI"] = "true"
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(tmp_path)],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=120,
    ).stdout


def test_a_skip_fails_under_ci_unless_it_is_about_the_machine(tmp_path):
    out = _run(tmp_path, ci=True)
    assert "1 failed, 1 passed, 1 skipped" in out, out
    assert "test_missing" in out and "torch is not installed" in out


def test_outside_ci_a_skip_is_a_skip(tmp_path):
    assert "1 passed, 2 skipped" in _run(tmp_path, ci=False)
