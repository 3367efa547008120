"""The runner survives dead workers and hung episodes, on the process pool and on Ray.

Real worker processes really die (they SIGKILL themselves, as the out-of-memory killer
would) and really hang (they sleep past the timeout and are killed); only the episode is
fake, a scripted one from :mod:`benchmarks.experiment.faults` named as the runner's
episode hook, so each run takes seconds. The real episode path is covered end to end by
``tests/test_paper_table.py`` (its module fixture and its Ray test).
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))  # benchmarks/ is not an installed package

from benchmarks.experiment.attempts import Ledger  # noqa: E402
from benchmarks.experiment.batches import Batch  # noqa: E402
from benchmarks.experiment.faults import HOOK, fault_batch, fault_spec  # noqa: E402
from benchmarks.experiment.records import Appender, load_records  # noqa: E402
from benchmarks.experiment.runner import RunSettings, run_experiment  # noqa: E402

FAULTS = {  # seed -> what the episode does
    1: "ok",
    2: "die_once",
    3: "die",
    4: "hang",
    5: "hang_once",
    6: "raise",
    7: "hang_setup",
}


def _specs(state: Path, faults: dict[int, str]) -> dict[int, object]:
    return {seed: fault_spec(fault, seed, state) for seed, fault in faults.items()}


def _settings(timeout_s: float, attempts: int = 2) -> RunSettings:
    # pin_cores off: pinning imports JAX in every worker, seconds each on this machine.
    return RunSettings(
        episode_hook=HOOK, episode_timeout_s=timeout_s, attempts=attempts, pin_cores=False
    )


def _lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def _check_outcomes(result, specs, jsonl: Path, backend: str, faults: dict[int, str]) -> None:
    rows, failures = result.rows, result.failures
    finished = {s for s, f in faults.items() if f in ("ok", "die_once", "hang_once")}
    assert {specs[s].key for s in finished} == set(rows)
    assert set(rows).isdisjoint(failures)
    attempts = {r["seed"]: r["attempts"] for r in rows.values()}
    assert attempts == {s: (1 if faults[s] == "ok" else 2) for s in finished}
    reasons = {f["seed"]: (f["reason"], f["attempts"]) for f in failures.values()}
    expected = {
        "die": ("worker died", 2),
        "hang": ("timeout", 2),
        "hang_setup": ("timeout", 2),
        "raise": ("error: RuntimeError: injected failure in seed ", 2),
    }
    assert set(reasons) == {s for s, f in faults.items() if f in expected}
    for seed, (reason, n) in reasons.items():
        want, want_n = expected[faults[seed]]
        assert reason.startswith(want), (seed, reason)
        assert n == want_n
    if backend == "pool":
        died = next(f for f in failures.values() if f["seed"] == 3)
        assert died["reason"] == "worker died (signal SIGKILL)"
        assert died["attempt_reasons"] == ["worker died (signal SIGKILL)"] * 2
    for f in failures.values():
        assert f["failed"] is True and f["backend"] == backend
        assert f["method"] == "pid" and f["condition"] == "main"
    # Every episode has exactly one line: a row or a failure record.
    lines = _lines(jsonl)
    assert sorted(r["seed"] for r in lines) == sorted(faults)
    assert sum(bool(r.get("failed")) for r in lines) == len(failures)
    assert len(result.failed) == len(failures) and result.ran == len(rows)
    assert result.retried == sum(n - 1 for n in attempts.values()) + len(failures)


def test_pool_replaces_dead_and_hung_workers_and_records_failures(tmp_path):
    specs = _specs(tmp_path, FAULTS)
    jsonl = tmp_path / "episodes.jsonl"
    t0 = time.perf_counter()
    result = run_experiment(
        list(specs.values()), jsonl, workers=2, settings=_settings(2.0), progress=False
    )
    wall = time.perf_counter() - t0
    _check_outcomes(result, specs, jsonl, "pool", FAULTS)
    # Hung attempts cost one timeout each (5 of 2 s here, on 2 workers), not forever.
    assert wall < 60
    # A resume runs nothing: the failure records are kept, the report will count them.
    text = jsonl.read_text()
    again = run_experiment(
        list(specs.values()), jsonl, workers=2, settings=_settings(2.0), progress=False
    )
    assert again.ran == 0 and not again.failed and jsonl.read_text() == text
    assert again.failures == result.failures and again.rows == result.rows


def test_a_retried_failure_that_finishes_supersedes_its_record(tmp_path):
    specs = _specs(tmp_path, {1: "die_once", 2: "raise"})
    jsonl = tmp_path / "episodes.jsonl"
    once = _settings(5.0, attempts=1)
    first = run_experiment(list(specs.values()), jsonl, workers=1, settings=once, progress=False)
    assert {f["seed"]: f["reason"] for f in first.failures.values()} == {
        1: "worker died (signal SIGKILL)",
        2: "error: RuntimeError: injected failure in seed 2",
    }
    assert not first.rows
    # Asked to, a resume runs the failed episodes again: seed 1 finishes this time.
    second = run_experiment(
        list(specs.values()), jsonl, workers=1, settings=once, progress=False, retry_failed=True
    )
    assert second.ran == 1 and [r["seed"] for r in second.rows.values()] == [1]
    assert [f["seed"] for f in second.failures.values()] == [2]
    records = load_records(jsonl)
    assert set(records.rows) == {specs[1].key} and set(records.failures) == {specs[2].key}
    assert len(_lines(jsonl)) == 4  # two failure records, a row, a new failure record


def test_a_batch_of_in_graph_episodes_is_retried_and_recorded_as_a_whole(tmp_path):
    # Two batches of two: in each, one episode dies once (first batch) or hangs (second).
    # The attempt is the program's: both episodes of a batch share its fate.
    faults = {11: "ok", 12: "die_once", 21: "ok", 22: "hang"}
    specs = fault_batch(faults, tmp_path)
    jsonl = tmp_path / "episodes.jsonl"
    t0 = time.perf_counter()
    result = run_experiment(
        specs, jsonl, workers=2, batch=2, settings=_settings(1.5), progress=False
    )
    wall = time.perf_counter() - t0
    assert {r["seed"]: r["attempts"] for r in result.rows.values()} == {11: 2, 12: 2}
    reasons = {f["seed"]: f["attempt_reasons"] for f in result.failures.values()}
    assert reasons == {21: ["timeout", "timeout"], 22: ["timeout", "timeout"]}
    lines = _lines(jsonl)  # both rows (with their attempts) and both failure records
    assert sorted(r["seed"] for r in lines) == [11, 12, 21, 22]
    assert result.retried == 4 and result.ran == 2 and len(result.failed) == 2
    # A batch's limit is the episode's times its episodes: 3 s here, two attempts each.
    assert 6.0 < wall < 60


def test_a_batch_episode_the_program_could_not_finish_is_recorded_at_once(tmp_path):
    # A non-finite control is the program's own deterministic outcome: no retry, even
    # with attempts left; the other episodes of the batch keep their rows.
    a, b = fault_batch({41: "ok", 42: "ok"}, tmp_path)
    jsonl = tmp_path / "episodes.jsonl"
    rows, failures = [], []
    with Appender(jsonl) as out:
        ledger = Ledger(out, _settings(5.0), "pool", rows.append, lambda s, r: failures.append(r))
        batch = Batch((a, b))
        ledger.start(batch)
        row = {"key": a.key, "seed": 41, "success": True}
        ledger.finished(batch, [("row", row), ("error", "error: non-finite control", "")])
    assert [r["seed"] for r in rows] == [41] and rows[0]["attempts"] == 1
    assert [(f["seed"], f["reason"], f["attempts"]) for f in failures] == [
        (42, "error: non-finite control", 1)
    ]
    assert ledger.retried == 0 and len(_lines(jsonl)) == 2


def _running(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie (an orphan init has not reaped)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


_DRIVER = """
import sys
sys.path.insert(0, {root!r})
from benchmarks.experiment.faults import HOOK, fault_spec
from benchmarks.experiment.runner import RunSettings, run_experiment
spec = fault_spec("hang", 1, {state!r})
settings = RunSettings(episode_hook=HOOK, episode_timeout_s=600, pin_cores=False)
run_experiment([spec], {jsonl!r}, workers=1, settings=settings, progress=False)
"""


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_a_worker_does_not_outlive_its_killed_driver(tmp_path):
    # SIGKILL of the driver runs none of its cleanup: the worker must notice by itself.
    import subprocess

    spec = fault_spec("hang", 1, tmp_path)
    code = _DRIVER.format(root=str(ROOT), state=str(tmp_path), jsonl=str(tmp_path / "e.jsonl"))
    driver = subprocess.Popen([sys.executable, "-c", code])
    pid_file = tmp_path / f"{spec.key}.pid"
    deadline = time.monotonic() + 120
    while not pid_file.exists() and driver.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    assert pid_file.exists(), "the worker never reached its episode"
    worker = int(pid_file.read_text())
    assert _running(worker)
    driver.kill()
    driver.wait()
    deadline = time.monotonic() + 10
    while _running(worker) and time.monotonic() < deadline:
        time.sleep(0.1)
    alive = _running(worker)
    if alive:
        os.kill(worker, signal.SIGKILL)
    assert not alive, "the worker went on hanging after its driver was killed"


def test_settings_reject_nonsense():
    with pytest.raises(ValueError):
        RunSettings(episode_timeout_s=0)
    with pytest.raises(ValueError):
        RunSettings(attempts=0)
    with pytest.raises(ValueError):
        RunSettings(episode_hook="no_colon")


@pytest.mark.ray
# JAX warns on any fork; Ray starts its daemons with fork + exec (no JAX state survives).
@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")
def test_ray_replaces_dead_and_hung_actors_and_records_failures(tmp_path, local_ray):
    faults = {1: "ok", 2: "die_once", 3: "die", 4: "hang", 6: "raise"}
    specs = _specs(tmp_path, faults)
    jsonl = tmp_path / "episodes.jsonl"
    result = run_experiment(
        list(specs.values()),
        jsonl,
        ray_address="local",
        settings=_settings(3.0),
        progress=False,
    )
    # A batch whose actor dies under one of its episodes runs again, whole.
    batch = fault_batch({31: "ok", 32: "die_once"}, tmp_path)
    batched = run_experiment(
        batch,
        tmp_path / "batch.jsonl",
        ray_address="local",
        batch=2,
        settings=_settings(3.0),
        progress=False,
    )
    assert result.backend == "ray" and result.workers == 2
    _check_outcomes(result, specs, jsonl, "ray", faults)
    assert batched.workers == 1 and not batched.failures
    assert {r["seed"]: r["attempts"] for r in batched.rows.values()} == {31: 2, 32: 2}
