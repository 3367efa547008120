"""``paper_table.py --engine jax``: batches on the pool, their rows, the resume, refusals."""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("highway_env")
pytest.importorskip("tqdm")

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.experiment import cli  # noqa: E402
from benchmarks.experiment.batches import Batch, check_in_graph, tasks  # noqa: E402
from benchmarks.experiment.conditions import CONDITIONS, episode_specs  # noqa: E402
from benchmarks.experiment.planner_choice import PlannerChoice  # noqa: E402
from benchmarks.experiment.runner import RunSettings, run_experiment  # noqa: E402
from benchmarks.experiment.seeds import SCALE_SEED_START  # noqa: E402
from mpcbuilder.driving.closed_loop.tasks import STAT_NAMES  # noqa: E402

STEPS = 40


def _specs(methods=("mpcbuilder", "direct"), seeds=(100, 101)):
    specs = episode_specs([CONDITIONS["main"]], seeds, methods, STEPS, PlannerChoice(), 256)
    return [dataclasses.replace(s, engine="jax") for s in specs]


def test_rows_keys_and_resume(tmp_path):
    specs = _specs()
    host_keys = {
        s.key
        for s in episode_specs(
            [CONDITIONS["main"]], (100, 101), ("mpcbuilder", "direct"), STEPS, PlannerChoice(), 256
        )
    }
    assert not host_keys & {s.key for s in specs}  # never a highway-env loop's row
    jsonl = tmp_path / "episodes.jsonl"
    # One pool worker, pinned to one core: both methods' batches, one after the other.
    settings = RunSettings(code="c0", jax_cache_dir=os.environ.get("MPCBUILDER_COMPILE_CACHE"))
    result = run_experiment(specs, jsonl, workers=1, batch=2, settings=settings, progress=False)
    assert result.ran == 4 and not result.failed and result.backend == "pool"
    assert result.workers == 1
    lines = [json.loads(x) for x in jsonl.read_text().splitlines()]
    assert sorted((r["method"], r["seed"]) for r in lines) == [
        ("direct", 100),
        ("direct", 101),
        ("mpcbuilder", 100),
        ("mpcbuilder", 101),
    ]
    for r in lines:
        assert r["engine"] == "jax" and r["code"] == "c0" and r["batch_size"] == 2
        assert r["attempts"] == 1 and len(r["worker"]["cores"]) == 1
        assert r["steps"] == STEPS and r["success"] is True
        assert set(r["builder_stats"]) == set(STAT_NAMES)  # the builder's counters, all
        assert r["planning_steps"] == 2  # a plan at step 0 and at step 30 of 40
        # each reckless lane change was one too-small gap's draw
        assert r["gap_draws"] >= r["reckless_decisions"] >= 0
    # one compilation per method (one batch size), charged to the batch's first episode
    assert sum(r["compilations"] for r in lines) == 2
    again = run_experiment(specs, jsonl, workers=1, batch=2, settings=settings, progress=False)
    assert again.ran == 0 and len(again.rows) == 4
    assert len(jsonl.read_text().splitlines()) == 4


def test_refuses_what_the_program_does_not_run(tmp_path):
    with pytest.raises(ValueError, match="MPC methods"):
        check_in_graph(_specs(methods=("pid",)))
    menu = [dataclasses.replace(s, builder={**s.builder, "menu": True}) for s in _specs()]
    with pytest.raises(ValueError, match="feasibility menu"):
        check_in_graph(menu)
    local = [dataclasses.replace(s, planner={"kind": "local"}) for s in _specs()]
    with pytest.raises(ValueError, match="offline planner"):
        run_experiment(local, tmp_path / "e.jsonl", progress=False)  # before any worker
    assert not (tmp_path / "e.jsonl").exists()


def test_tasks_batch_each_group_in_order_and_leave_the_rest_alone():
    jax_specs = _specs(seeds=(1, 2, 3, 4, 5))  # mpcbuilder 1..5, direct 1..5
    host = episode_specs([CONDITIONS["main"]], (7,), ("pid",), STEPS, PlannerChoice(), 256)
    work = tasks([*host, *jax_specs], 2)
    assert [type(t).__name__ for t in work] == ["Batch"] * 6 + ["EpisodeSpec"]
    assert [(t.method, t.seeds) for t in work[:6]] == [
        ("mpcbuilder", [1, 2]),
        ("mpcbuilder", [3, 4]),
        ("mpcbuilder", [5]),
        ("direct", [1, 2]),
        ("direct", [3, 4]),
        ("direct", [5]),
    ]
    assert work[6] is host[0]
    with pytest.raises(ValueError, match="share"):
        Batch((jax_specs[0], jax_specs[5]))  # two methods in one program
    with pytest.raises(ValueError, match="at least one"):
        tasks(jax_specs, 0)


def test_command_line_episodes_and_engine():
    args = cli.parse_args(["--engine", "jax", "--episodes", "3", "--methods", "mpcbuilder"])
    assert args.engine == "jax" and args.seeds == [SCALE_SEED_START + i for i in range(3)]
    for bad in (
        ["--episodes", "0"],
        ["--episodes", "2", "--seeds", "1"],
        ["--engine", "jax", "--planner", "local"],
        ["--batch", "0"],
    ):
        with pytest.raises(SystemExit):
            cli.parse_args(bad)


def test_the_engines_comparison_statistics():
    from benchmarks.closed_loop import COUNTS, compare, sign_flip_p, summary

    assert sign_flip_p(np.zeros(5)) == 1.0
    # ten equal positive differences: only the all-plus and all-minus signs are as
    # extreme, 2 / 2**10 = 0.00195 (Monte Carlo with 20000 draws)
    assert 0.001 < sign_flip_p(np.ones(10)) < 0.004
    # (2, 1): |mean| is 1.5 for (+, +) and (-, -), 0.5 for the other two: p = 1/2;
    # a lone nonzero difference is as extreme under every flip: p = 1
    assert 0.45 < sign_flip_p(np.array([2.0, 1.0])) < 0.55
    assert sign_flip_p(np.array([1.0, 0, 0, 0])) > 0.99
    row = dict.fromkeys(COUNTS, 1.0)
    a = [
        dict(row, seed=1, success=True, collision=False),
        dict(row, seed=2, success=False, collision=True, assisted=3.0),
    ]
    b = [
        dict(row, seed=2, success=False, collision=False),
        dict(row, seed=1, success=True, collision=False),
        dict(row, seed=9, success=True, collision=False),
    ]
    out = compare(a, b)  # paired by seed; seed 9 has no partner
    assert out["episodes"] == 2 and out["success_agree"] == 2 and out["collision_agree"] == 1
    assert out["assisted"]["jax"] == 4.0 and out["assisted"]["highway_env"] == 2.0
    assert out["assisted"]["mean_diff"] == 1.0
    # a count one engine's rows do not have is left out, not read as zero
    del b[0]["gap_draws"]
    assert "gap_draws" not in compare(a, b) and "assisted" in compare(a, b)
    # reckless lane changes per too-small gap: 4 of 20 draws; Wilson's 95 % interval for
    # 4/20 is [0.0807, 0.4160] (Newcombe's method 3)
    rows = [dict(a[0], reckless_decisions=3.0, gap_draws=10.0), dict(a[0], gap_draws=10.0)]
    rate, low, high = summary(rows)["reckless_per_draw"]
    assert rate == 0.2 and round(low, 4) == 0.0807 and round(high, 4) == 0.4160
    assert "reckless_per_draw" not in summary(b)  # b[0] has no draws recorded
