"""Helpers of the local-server tests."""

from __future__ import annotations


def process_gone(pid: int) -> bool:
    """True when ``pid`` is not a running process (a zombie counts as gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ", 1)[1].startswith("Z")
    except (FileNotFoundError, ProcessLookupError):
        return True
