"""CI's rule for skips, as a pytest hook (imported by tests/conftest.py)."""

from __future__ import annotations

import os

import pytest

# Under CI a skip is a failure: CI installs everything the tests need (the dev extra), so
# a skip there means a dependency went missing silently. Skips that are about the machine,
# not the installation, say so with the "machine:" prefix in their reason.
MACHINE_SKIP = "machine:"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if not (os.environ.get("CI") and report.skipped) or hasattr(report, "wasxfail"):
        return
    reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
    if MACHINE_SKIP not in reason:
        report.outcome = "failed"
        report.longrepr = f"skipped under CI (CI must run every test): {reason}"
