"""Fake episodes that die, hang or raise on purpose: for tests and fault injection only.

Name :func:`scripted` as the runner's episode hook
(``RunSettings(episode_hook="benchmarks.experiment.faults:scripted")``) and the workers run
it instead of the simulator, so the runner's fault handling can be tested in seconds with
real processes that really die and really hang. What an episode does is written in its
spec: :func:`fault_spec` puts the behaviour and a state folder into the planner field
(which is part of the key, so each test's episodes are its own):

- ``"ok"``: finishes at once;
- ``"die"``: its worker process SIGKILLs itself (as the out-of-memory killer would);
- ``"die_once"``: dies on its first attempt, finishes on the next one;
- ``"hang"``: sleeps forever in the episode phase (writing its process id into
  ``<state>/<key>.pid`` first); ``"hang_setup"``: in the setup phase;
- ``"hang_once"``: hangs on its first attempt, finishes on the next one;
- ``"raise"``: raises :class:`RuntimeError`.

"Once" is remembered in files of the state folder, shared by all the workers of a machine.

:func:`fault_batch` makes in-graph specs of one group (their planner field names every
seed's fault), which the runner batches (:mod:`~benchmarks.experiment.batches`): the
hook then runs per episode of the batch, so one episode that dies or hangs takes its
batch's attempt with it.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path
from typing import Any

from benchmarks.experiment.conditions import EpisodeSpec

__all__ = ["FAULTS", "HOOK", "fault_batch", "fault_spec", "scripted"]

#: The hook's name for ``RunSettings.episode_hook``.
HOOK = "benchmarks.experiment.faults:scripted"

FAULTS = ("ok", "die", "die_once", "hang", "hang_setup", "hang_once", "raise")


def fault_spec(
    fault: str, seed: int, state_dir: str | Path, method: str = "pid", condition: str = "main"
) -> EpisodeSpec:
    """An episode spec that :func:`scripted` runs as ``fault``."""
    if fault not in FAULTS:
        raise ValueError(f"fault must be one of {FAULTS}, got {fault!r}")
    planner = {"kind": "fault", "fault": fault, "state": str(state_dir)}
    return EpisodeSpec(condition, method, seed, max_steps=1, planner=planner, builder=None)


def fault_batch(
    faults: dict[int, str], state_dir: str | Path, method: str = "mpcbuilder"
) -> list[EpisodeSpec]:
    """In-graph specs, one per ``seed: fault``, that the runner puts in one group."""
    bad = set(faults.values()) - set(FAULTS)
    if bad:
        raise ValueError(f"faults must be among {FAULTS}, got {sorted(bad)}")
    planner = {
        "kind": "fault",
        "faults": {str(seed): fault for seed, fault in faults.items()},
        "state": str(state_dir),
    }
    return [
        EpisodeSpec("main", method, seed, max_steps=1, planner=planner, builder=None, engine="jax")
        for seed in faults
    ]


def _first_attempt(spec: EpisodeSpec) -> bool:
    marker = Path(spec.planner["state"]) / f"{spec.key}.tried"
    try:
        marker.touch(exist_ok=False)
    except FileExistsError:
        return False
    return True


def _hang(spec: EpisodeSpec) -> None:
    # The hanging worker's pid, for a test that checks who outlives whom; written then
    # renamed, so a reader that sees the file never reads it half-written.
    pid_file = Path(spec.planner["state"]) / f"{spec.key}.pid"
    pid_file.with_suffix(".pid.tmp").write_text(str(os.getpid()))
    pid_file.with_suffix(".pid.tmp").replace(pid_file)
    while True:
        time.sleep(3600)


def scripted(spec: EpisodeSpec, phase: str) -> dict[str, Any] | None:
    """The fake episode ``spec.planner["fault"]``; ``phase`` is ``"setup"`` or ``"episode"``.

    Returns:
      In the episode phase, the outcome fields of a finished episode (a successful one,
      no lane change) for the row.
    """
    fault = spec.planner.get("fault") or spec.planner["faults"][str(spec.seed)]
    if phase == "setup":
        if fault == "hang_setup":
            _hang(spec)
        return None
    if fault == "die" or (fault == "die_once" and _first_attempt(spec)):
        os.kill(os.getpid(), signal.SIGKILL)
        time.sleep(60)  # the signal is on its way
    if fault == "hang" or (fault == "hang_once" and _first_attempt(spec)):
        _hang(spec)
    if fault == "raise":
        raise RuntimeError(f"injected failure in seed {spec.seed}")
    return {"success": True, "collision": False, "offroad": False, "steps": 1, "wall_s": 0.0}
