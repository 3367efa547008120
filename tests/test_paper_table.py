"""The paper's experiment pipeline (``benchmarks/paper_table.py``), end to end but tiny.

One module-scoped run — 2 seeds × 3 methods × 60 control steps, 2 spawned workers, the real
highway-env, MPC Builder and offline planner — is shared by the checks of the JSONL, of the
report, of the resume and of the Ray backend (which must reproduce the pool's rows).
K = 256 samples keeps the MPPI steps cheap; it is the same code path as K = 1024.

The report's arithmetic is checked on hand-built rows whose expected cells are worked out
by hand and written in the test (never recomputed with the project's functions), failed
episodes included; the statistics against published values, without any simulation. The
runner's fault handling (dead and hung workers) is in ``tests/test_runner_faults.py``.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("highway_env")
pytest.importorskip("tqdm")
pytest.importorskip("matplotlib")

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    # benchmarks/ is not an installed package: a bare `pytest` (unlike `python -m pytest`)
    # does not put the repository on sys.path.
    sys.path.insert(0, str(ROOT))

from benchmarks import paper_table  # noqa: E402
from benchmarks.experiment import cli  # noqa: E402
from benchmarks.experiment.conditions import (  # noqa: E402
    CONDITIONS,
    METHOD_NAMES,
    episode_specs,
    literal_part_condition,
    sweep_condition,
)
from benchmarks.experiment.records import failure_record, load_records  # noqa: E402
from benchmarks.experiment.report import render_report  # noqa: E402
from benchmarks.experiment.runner import (  # noqa: E402
    RunSettings,
    comparable,
    load_rows,
    run_experiment,
)
from benchmarks.experiment.seeds import QUICK_SEEDS, RECKLESSNESS_SWEEP, SEEDS  # noqa: E402
from benchmarks.experiment.stats import bootstrap_ci, wilson  # noqa: E402
from mpcbuilder.driving.envs.highway_setup import LITERAL_PARTS  # noqa: E402
from planner.hurried import DEFAULT_RECKLESSNESS  # noqa: E402

SEEDS_UNDER_TEST = (100, 101)
STEPS = 60
ARGS = [
    "--seeds", *map(str, SEEDS_UNDER_TEST), "--steps", str(STEPS), "--samples", "256",
    "--workers", "2", "--no-progress", "--minimal-warmup",
]  # fmt: skip


def _strict_json(line: str) -> dict:
    def reject(name: str) -> None:
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(line, parse_constant=reject)


@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper_table")
    cache = tmp_path_factory.mktemp("jax_cache")  # shared with the Ray run below
    argv = [*ARGS, "--out", str(out), "--jax-cache", str(cache)]
    rc = paper_table.main(argv)
    jsonl = out / "episodes.jsonl"
    text = jsonl.read_text()
    return SimpleNamespace(
        out=out,
        argv=argv,
        cache=cache,
        rc=rc,
        jsonl=jsonl,
        jsonl_text=text,
        rows=[_strict_json(line) for line in text.splitlines()],
        report=(out / "report.md").read_text(),
    )


def _by(rows, method):
    return sorted((r for r in rows if r["method"] == method), key=lambda r: r["seed"])


# -- the JSONL of the real run ---------------------------------------------------------------


def test_one_strict_json_line_per_episode(experiment):
    assert experiment.rc == 0
    rows = experiment.rows
    assert sorted((r["method"], r["seed"]) for r in rows) == [
        ("direct", 100), ("direct", 101), ("mpcbuilder", 100), ("mpcbuilder", 101),
        ("pid", 100), ("pid", 101),
    ]  # fmt: skip
    assert len({r["key"] for r in rows}) == 6
    for r in rows:
        assert r["condition"] == "main" and r["attempts"] == 1 and "failed" not in r
        assert r["method_name"] == {"pid": "LVLM2PID", "direct": "LVLM2MPC",
                                    "mpcbuilder": "LVLM-MPCBuilder"}[r["method"]]  # fmt: skip
        assert r["backend"] == "pool"
        # Every method is recorded at 20 Hz, PID included (meta-actions at 1 Hz).
        assert r["dt"] == 0.05
        assert r["n_steps"] == 60 and 1 <= r["steps"] <= 60


def test_rows_follow_the_loop_s_schedule(experiment):
    for r in experiment.rows:
        ended_early = r["collision"] or r["offroad"]
        assert r["success"] == (not ended_early and r["steps"] == 60)
        assert r["planner_fallbacks"] == 0
        # Travel distance is the x progress: at most ~35 m/s over the 3 s of an episode.
        assert 0 < r["travel_distance_m"] < 105.0
        assert r["planner"]["kind"] == "offline"
        assert r["planner"]["recklessness"] == DEFAULT_RECKLESSNESS[True]
        assert r["planner"]["speed_commands"] == (r["method"] == "pid")
        if r["method"] == "pid":
            # A plan every 20 steps (1 Hz at 20 Hz): at steps 0, 20 and 40 of 60.
            if r["steps"] == 60:
                assert r["planning_steps"] == 3
            assert r["builder"] is None and r["compilations"] == 0
        else:
            # A plan at step 0, then after 30 steps that are not iOCP steps: 1 or 2 in 60.
            assert r["planning_steps"] in (1, 2)
            assert r["builder"]["use_switcher"] == (r["method"] == "mpcbuilder")
            assert r["controller_latency_ms"]["p50"] > 0
        if r["method"] != "mpcbuilder":
            assert r["assisted"] == r["rejected"] == 0


# -- the report, from hand-built rows -------------------------------------------------------
#
# Three seeds per method in the main condition, every number written out; the expected
# cells are worked out by hand (Wilson intervals from the closed form, z = 1.96):
#   PID:  planning steps 3 + 2 + 3 = 8; LC decisions 1 + 2 + 0 = 3; success 2/3 ->
#         Wilson [20.8, 93.9] %; LCs executed 1 + 2 + 0 = 3, safe 1 + 1 + 0 = 2 -> 66.7 %,
#         [20.8, 93.9]; travel distance (60 + 40 + 65) / 3 = 55 m.
#   MPC:  planning steps 2 × 3 = 6; success 3/3 -> [43.9, 100.0] %; safe 2/2 -> 100.0,
#         [34.2, 100.0].
#   MPCB: seed 102 failed (timeout twice): 2 finished episodes; planning steps 2 + 2 = 4;
#         LC decisions 2 + 1 = 3, unsafe at decision 0 + 1 = 1 -> 33.3 %, [6.1, 79.2];
#         assisted 1, rejected 1; success 2/2 -> [34.2, 100.0] %.

_CODE = "c0de"


def _row(method, seed, **fields):
    spec = next(s for s in _hand_specs() if s.method == method and s.seed == seed)
    base = {
        "key": spec.key, "condition": "main", "method": method, "seed": seed,
        "method_name": METHOD_NAMES[method], "max_steps": 60, "n_steps": 60, "steps": 60,
        "dt": 0.05, "planner": spec.planner, "builder": spec.builder, "success": True,
        "collision": False, "offroad": False, "planning_steps": 2,
        "lane_change_decisions": 0, "unsafe_lane_change_decisions": 0,
        "lane_changes_executed": 0, "safe_lane_changes": 0, "lane_change_events": [],
        "assisted": 0, "rejected": 0, "refused": 0, "reckless_decisions": 0,
        "planner_fallbacks": 0, "travel_distance_m": 60.0, "mean_speed_mps": 20.0,
        "rms_jerk_mps3": 1.0, "min_ttc_s": None, "controller_latency_ms": {"p50": 2.0, "p99": 4.0},
        "compilations": 0, "wall_s": 1.0, "code": _CODE,
    }  # fmt: skip
    return {**base, **fields}


def _events(*gaps):
    return [{"min_gap": g, "safe": g >= 5.0} for g in gaps]


def _hand_specs():
    return episode_specs([CONDITIONS["main"]], [100, 101, 102], max_steps=60)


def _hand_rows():
    rows = [
        _row("pid", 100, planning_steps=3, lane_change_decisions=1, lane_changes_executed=1,
             safe_lane_changes=1, lane_change_events=_events(7.5)),
        _row("pid", 101, planning_steps=2, lane_change_decisions=2, lane_changes_executed=2,
             safe_lane_changes=1, lane_change_events=_events(6.0, 1.2), success=False,
             collision=True, steps=41, travel_distance_m=40.0),
        _row("pid", 102, planning_steps=3, travel_distance_m=65.0),
        _row("direct", 100, lane_change_decisions=1, lane_changes_executed=1,
             safe_lane_changes=1, lane_change_events=_events(9.0)),
        _row("direct", 101, lane_change_decisions=1, lane_changes_executed=1,
             safe_lane_changes=1, lane_change_events=_events(5.0)),
        _row("direct", 102, lane_change_decisions=1),
        _row("mpcbuilder", 100, lane_change_decisions=2, lane_changes_executed=1,
             safe_lane_changes=1, lane_change_events=_events(8.0), assisted=1),
        _row("mpcbuilder", 101, lane_change_decisions=1, unsafe_lane_change_decisions=1,
             lane_changes_executed=1, safe_lane_changes=1, lane_change_events=_events(5.5),
             rejected=1),
    ]  # fmt: skip
    return {r["key"]: r for r in rows}


def _hand_failure():
    spec = next(s for s in _hand_specs() if s.method == "mpcbuilder" and s.seed == 102)
    return {spec.key: failure_record(spec, ["timeout", "timeout"], "killed", wall_s=12.0,
                                     backend="pool", code=_CODE)}  # fmt: skip


def _hand_report(failures=None):
    meta = {"seeds": [100, 101, 102], "max_steps": 60, "planner": "hand-built rows",
            "num_samples": 256}  # fmt: skip
    return render_report(_hand_specs(), _hand_rows(), [CONDITIONS["main"]], meta, failures=failures)


def _table2_block(report: str, method: str) -> dict[str, list[str]]:
    """``label -> cells`` of one method's block in Table II."""
    section = report.split("## Table II")[1].split("\n## ")[0]
    lines = section.splitlines()
    name = METHOD_NAMES[method]
    start = next(i for i, ln in enumerate(lines) if ln.startswith(f"| **{name}"))
    block = {}
    for ln in lines[start + 1 :]:
        if not ln.startswith("| ") or ln.startswith("| **"):
            break
        cells = [c.strip() for c in ln.strip("|").split("|")]
        block[cells[0]] = cells[1:]
    return block


def test_table2_from_hand_built_rows_next_to_the_papers_values():
    report = _hand_report(_hand_failure())
    pid = _table2_block(report, "pid")
    assert pid["No. of LVLM task planning steps"] == ["8", "", "728"]
    assert pid["No. of lane change decisions"] == ["3", "", "138"]
    assert pid["Success rate"] == ["2/3", "[20.8, 93.9] %", "4/30"]
    assert pid["Safe lane-changing rate [%]"] == ["66.7", "[20.8, 93.9]", "91.3"]
    assert "No. of lane changes assisted by MPC Builder" not in pid
    direct = _table2_block(report, "direct")
    assert direct["No. of LVLM task planning steps"] == ["6", "", "860"]
    assert direct["Success rate"] == ["3/3", "[43.9, 100.0] %", "30/30"]
    assert direct["Safe lane-changing rate [%]"] == ["100.0", "[34.2, 100.0]", "94.8"]
    mpcb = _table2_block(report, "mpcbuilder")
    assert mpcb["No. of LVLM task planning steps"] == ["4", "", "832"]
    assert mpcb["No. of lane change decisions"] == ["3", "", "133"]
    assert mpcb["No. of lane changes assisted by MPC Builder"] == ["1", "", "7"]
    assert mpcb["No. of lane changes rejected by MPC Builder"] == ["1", "", "2"]
    assert mpcb["Success rate"] == ["2/2", "[34.2, 100.0] %", "30/30"]
    assert (
        "ours 1/3 (33.3 %, 95 % CI [6.1, 79.2]); paper 9/133 (6.8 %, counted as assisted + "
        "rejected)" in report
    )
    # Mean travel distance of PID's three episodes, (60 + 40 + 65) / 3.
    assert "| `main` | LVLM2PID | 8 | 55 [" in report


def test_failed_episodes_are_counted_not_dropped():
    report = _hand_report(_hand_failure())
    assert "Episodes in this report: 8 of 9; **1 failed** every attempt" in report
    assert "**incomplete" not in report
    # Table II: a line of its own per method, 0 where none failed.
    assert _table2_block(report, "mpcbuilder")["Episodes failed (not in any count below)"] == [
        "1", "", "–"]  # fmt: skip
    assert _table2_block(report, "pid")["Episodes failed (not in any count below)"] == [
        "0", "", "–"]  # fmt: skip
    # The metrics table: episodes finished, then failed.
    assert "| `main` | LVLM-MPCBuilder | 2 | 1 | 2/2 | [34.2, 100.0] |" in report
    assert "| `main` | LVLM2PID | 3 | 0 | 2/3 | [20.8, 93.9] |" in report
    # Listed with their reasons, in the episodes table and in a section of their own.
    assert "| `main` | LVLM-MPCBuilder | 102 | **failed** | – |" in report
    failed = report.split("## Failed episodes")[1]
    assert "| `main` | LVLM-MPCBuilder | 102 | timeout | timeout; timeout |" in failed
    # Without failures, Table II is the paper's layout and there is no such section.
    clean = _hand_report()
    assert "Episodes failed" not in clean and "## Failed episodes" not in clean
    assert "Episodes in this report: 8 of 9 — **incomplete: rerun to resume**." in clean


def test_jsonl_of_earlier_runs_and_failure_records_load(tmp_path):
    rows = list(_hand_rows().values())
    old = {k: v for k, v in rows[0].items() if k != "attempts"}  # written before attempts
    (failure,) = _hand_failure().values()
    finished_later = {**rows[1], "attempts": 2}
    path = tmp_path / "episodes.jsonl"
    lines = [json.dumps(old), json.dumps({**failure, "key": rows[1]["key"]}),
             json.dumps(finished_later), json.dumps(failure), '{"key": "torn", "succ']  # fmt: skip
    path.write_text("\n".join(lines))
    records = load_records(path)
    # The old row loads as it is; a failure followed by a finished row is finished; the
    # failure record stands; the torn line is skipped.
    assert records.rows == {old["key"]: old, rows[1]["key"]: finished_later}
    assert records.failures == {failure["key"]: failure}
    assert load_rows(path) == records.rows


# -- the report of the real run --------------------------------------------------------------


def test_report_of_the_run_lists_every_episode_and_the_settings(experiment):
    report = experiment.report
    assert "Episodes in this report: 6 of 6." in report
    assert "**incomplete" not in report and "different code versions" not in report
    assert "Episodes failed" not in report and "## Failed episodes" not in report
    assert "60 control steps (3 s of the paper's 50 s)" in report
    assert "Seeds (2): 100, 101" in report
    assert "MPPI K = 256" in report
    episodes = report.split("## Episodes")[1].split("\n## ")[0]
    for r in experiment.rows:
        fate = "yes" if r["success"] else ("collision" if r["collision"] else "off-road")
        line = (
            f"| `main` | {r['method_name']} | {r['seed']} | {fate} | "
            f"{r['travel_distance_m']:.0f} | {r['lane_change_decisions']} | "
            f"{r['lane_changes_executed']} | {r['safe_lane_changes']} |"
        )
        assert line in episodes
    assert (experiment.out / "safety_by_method.png").stat().st_size > 1000
    # No ablation was asked for: no Table III, no Fig. 7, no sweep.
    assert "## Table III" not in report and "## Fig. 7" not in report


# -- resume --------------------------------------------------------------------------------


def test_resume_does_nothing_then_redoes_only_a_torn_row(experiment):
    # A finished run started again: nothing runs, nothing is appended, same report.
    assert paper_table.main(experiment.argv) == 0
    assert experiment.jsonl.read_text() == experiment.jsonl_text
    assert (experiment.out / "report.md").read_text() == experiment.report

    # Killed while writing the last line: that episode (and only it) runs again, with the
    # same outcome and the same report.
    lines = experiment.jsonl_text.splitlines()
    torn = next(i for i, r in enumerate(experiment.rows) if r["method"] == "pid")
    kept = [ln for i, ln in enumerate(lines) if i != torn]
    experiment.jsonl.write_text("\n".join(kept) + "\n" + lines[torn][: len(lines[torn]) // 2])
    assert len(load_rows(experiment.jsonl)) == len(lines) - 1
    assert paper_table.main(experiment.argv) == 0
    rows = [
        _strict_json(ln)
        for ln in experiment.jsonl.read_text().splitlines()
        if ln.startswith("{") and ln.endswith("}")
    ]
    assert len(rows) == len(lines)
    redone = rows[-1]
    assert redone["key"] == experiment.rows[torn]["key"]
    assert comparable(redone) == comparable(experiment.rows[torn])
    # The outcome sections agree (the timing columns measure this rerun, so they may not).
    report = (experiment.out / "report.md").read_text()
    for section in ("## Table II", "Safety. Rates", "## Episodes"):
        assert _section(report, section) == _section(experiment.report, section)


def test_resume_says_when_the_rows_it_reuses_come_from_other_code(experiment, tmp_path, capsys):
    # Rows of another code fingerprint are reused as they are (resume never reruns a
    # finished episode), but the run says so instead of passing them off as this code's.
    old = [{**r, "code": "0123456789ab"} for r in experiment.rows]
    (tmp_path / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in old))
    argv = list(experiment.argv)
    argv[argv.index("--out") + 1] = str(tmp_path)
    capsys.readouterr()
    assert paper_table.main(argv) == 0
    err = capsys.readouterr().err
    assert f"ran 0 episodes ({len(old)} found in the JSONL)" in err
    assert f"warning: {len(old)} of the episodes found in" in err
    assert "come from other code" in err
    # This code's own rows (the fixture's run) raise no such warning.
    capsys.readouterr()
    assert paper_table.main(experiment.argv) == 0
    assert "come from other code" not in capsys.readouterr().err


def _section(report: str, heading: str) -> str:
    return report.split(heading)[1].split("\n\n|")[1].split("\n\n")[0]


# -- Ray -----------------------------------------------------------------------------------


@pytest.mark.ray
# JAX warns on any fork; Ray starts its daemons with fork + exec (no JAX state survives).
@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")
def test_ray_backend_reproduces_the_pool(experiment, tmp_path, local_ray):
    args = paper_table.parse_args(experiment.argv)
    # One seed of each method: the backend runs every episode the same way.
    specs = episode_specs(
        paper_table.conditions_for(args),
        args.seeds[:1],
        args.methods,
        args.steps,
        cli.planner_choice(args),
        args.samples,
    )
    result = run_experiment(
        specs,
        tmp_path / "ray.jsonl",
        ray_address="local",
        progress=False,
        settings=RunSettings(jax_cache_dir=str(experiment.cache), warmup="minimal"),
    )
    assert not result.failed and result.ran == len(specs)
    pool = {r["key"]: r for r in experiment.rows if r["seed"] == args.seeds[0]}
    assert len(pool) == 3 and set(result.rows) == set(pool)
    for key, row in result.rows.items():
        assert row["backend"] == "ray"
        assert comparable(row) == comparable(pool[key]), (row["method"], row["seed"])


# -- specs and seeds (no simulation) -------------------------------------------------------


def test_seeds_are_thirty_fixed_distinct_integers():
    assert len(SEEDS) == 30 and len(set(SEEDS)) == 30
    assert all(isinstance(s, int) for s in SEEDS)
    assert QUICK_SEEDS == SEEDS[:2]
    assert set(SEEDS).isdisjoint(range(8))  # the planner's calibration seeds


def test_spec_keys_follow_the_resolved_settings():
    main = episode_specs([CONDITIONS["main"]], [100])
    keys = {s.method: s.key for s in main}
    # The sweep point equal to the default recklessness is the same episode.
    default = DEFAULT_RECKLESSNESS[True]
    swept = episode_specs([sweep_condition(default)], [100])
    assert {s.method: s.key for s in swept} == keys
    assert all(s.condition == f"reckless_{default:g}" for s in swept)
    # Switching the iOCP off changes the proposed method's episode only.
    no_iocp = episode_specs([CONDITIONS["no_iocp"]], [100])
    assert [s.method for s in no_iocp] == ["mpcbuilder"]
    assert no_iocp[0].key != keys["mpcbuilder"] and no_iocp[0].builder["n_max"] == 0
    # No safety instruction: a more reckless planner for every method.
    no_safety = episode_specs([CONDITIONS["no_safety"]], [100])
    assert all(s.planner["recklessness"] == DEFAULT_RECKLESSNESS[False] for s in no_safety)
    assert {s.key for s in no_safety}.isdisjoint(keys.values())
    # The episode length and the seed are part of the episode.
    assert episode_specs([CONDITIONS["main"]], [100], max_steps=60)[0].key != main[0].key
    assert episode_specs([CONDITIONS["main"]], [101])[0].key != main[0].key
    assert set(DEFAULT_RECKLESSNESS.values()) <= set(RECKLESSNESS_SWEEP)


def test_beyond_paper_conditions_change_only_the_episodes_they_concern():
    keys = {s.method: s.key for s in episode_specs([CONDITIONS["main"]], [100])}
    # The NPCs seeing the ego: a scenario change for the two MPC methods; LVLM2PID's ego
    # has its own target speed already, so its episode is the main one.
    seen = {s.method: s for s in episode_specs([CONDITIONS["ego_seen"]], [100])}
    assert seen["pid"].key == keys["pid"] and seen["pid"].scenario is None
    for m in ("mpcbuilder", "direct"):
        assert seen[m].scenario == {"ego_target_speed": 30.0} and seen[m].key != keys[m]
    # Algorithm 2 as written (no lesser-evil rule): the proposed method's builder only.
    (alg2,) = episode_specs([CONDITIONS["algorithm2"]], [100])
    assert alg2.builder["lesser_evil"] is False and alg2.key != keys["mpcbuilder"]
    main = episode_specs([CONDITIONS["main"]], [100])
    assert main[0].builder["lesser_evil"] is True and "lesser_evil" not in main[1].builder
    # One Table I form reverted: the proposed method, a key of its own.
    part = episode_specs([literal_part_condition("shaping")], [100])
    assert [(s.method, s.builder["literal"]) for s in part] == [("mpcbuilder", ["shaping"])]
    assert {s.key for s in part}.isdisjoint(keys.values())
    with pytest.raises(ValueError, match="unknown literal part"):
        literal_part_condition("shapping")
    args = paper_table.parse_args(["--literal-parts", "--ego-seen", "--algorithm2"])
    names = [c.name for c in paper_table.conditions_for(args)]
    assert names == ["main"] + [f"literal_{p}" for p in LITERAL_PARTS] + [
        "ego_seen",
        "algorithm2",
    ]
    args = paper_table.parse_args(["--literal-parts", "euclidean"])
    assert [c.name for c in paper_table.conditions_for(args)] == ["main", "literal_euclidean"]
    # Without the iOCP of a task with itself: the proposed method's builder only, keyed
    # apart, and reaching the builder and the in-graph controller the workers make.
    from benchmarks.experiment.factories import make_builder
    from mpcbuilder.driving.closed_loop import controller

    (no_self,) = episode_specs([CONDITIONS["no_self_iocp"]], [100])
    assert no_self.builder["self_iocp"] is False and no_self.key != keys["mpcbuilder"]
    assert all("self_iocp" not in s.builder for s in main[:2])  # earlier rows keep keys
    built = make_builder(no_self)
    assert built.switcher.self_iocp is False and controller(built).self_iocp is False
    assert make_builder(main[0]).switcher.self_iocp is True
    (kept,) = episode_specs([CONDITIONS["self_iocp_keep_lane"]], [100])
    assert kept.builder["self_iocp"] == "keep_lane" and kept.key not in {
        no_self.key,
        *keys.values(),
    }
    assert controller(make_builder(kept)).self_iocp == "keep_lane"
    args = paper_table.parse_args(["--self-iocp-keep-lane", "--no-self-iocp", "--algorithm2"])
    names = [c.name for c in paper_table.conditions_for(args)]
    assert names == ["main", "algorithm2", "no_self_iocp", "self_iocp_keep_lane"]


def test_controller_options_reach_the_builder_only_where_set():
    from benchmarks.experiment.factories import make_builder

    main = {s.method: s for s in episode_specs([CONDITIONS["main"]], [100])}
    specs = episode_specs([CONDITIONS["ess_floor"]], [100])
    assert [s.method for s in specs] == ["mpcbuilder", "direct"]
    for s in specs:
        assert s.builder["min_ess"] == 0.01 and s.key != main[s.method].key
        assert "min_ess" not in main[s.method].builder  # earlier rows keep their keys
    # The braking-leader ACC is the default: its named condition shares main's episodes,
    # and Table I's constant-speed leader is the literal part, keyed as the rows that ran
    # it before the default changed (no leader_decel in the key).
    for s in episode_specs([CONDITIONS["braking_leader"]], [100]):
        assert s.key == main[s.method].key
        assert s.builder["leader_decel"] == 4.0 and s.builder["engage_at_safe_distance"]
    b = make_builder(main["direct"]).assigner
    assert float(b.adaptive_cruise.leader_decel) == 4.0 and b.engage_at_safe_distance
    (paper_spec,) = episode_specs([literal_part_condition("braking_leader")], [100])
    assert "leader_decel" not in paper_spec.builder
    assert "engage_at_safe_distance" not in paper_spec.builder
    paper = make_builder(paper_spec).assigner
    assert float(paper.adaptive_cruise.leader_decel) == 0.0 and not paper.engage_at_safe_distance
    for s in episode_specs([CONDITIONS["literal"]], [100]):
        assert "leader_decel" not in s.builder  # Table I as written: the paper's ACC
    b = make_builder(episode_specs([CONDITIONS["ess_floor"]], [100])[0])
    assert float(b.solver.params.min_ess) == pytest.approx(0.01) and b.solver.params.ess_floor
    # MPPI's updates per step: both methods, keyed only when not the paper's one
    iterated = episode_specs([CONDITIONS["mppi_iterations"]], [100])
    assert [s.method for s in iterated] == ["mpcbuilder", "direct"]
    for s in iterated:
        assert s.builder["mppi_iterations"] == 3 and s.key != main[s.method].key
        assert "mppi_iterations" not in main[s.method].builder
        assert make_builder(s).solver.params.iterations == 3
    assert make_builder(main["mpcbuilder"]).solver.params.iterations == 1
    for s in episode_specs([CONDITIONS["mppi_iterations_ess"]], [100]):
        params = make_builder(s).solver.params
        assert params.iterations == 3 and float(params.min_ess) == pytest.approx(0.01)
    flags = ["--braking-leader", "--ess-floor", "--mppi-iterations-ess", "--mppi-iterations"]
    names = [c.name for c in paper_table.conditions_for(paper_table.parse_args(flags))]
    assert names == [
        "main",
        "braking_leader",
        "ess_floor",
        "mppi_iterations",
        "mppi_iterations_ess",
    ]


def test_the_default_s_three_options_and_the_conditions_without_them():
    from benchmarks.experiment.factories import make_builder
    from benchmarks.experiment.options_report import option_conditions

    def settings(name):
        return {s.method: s for s in episode_specs([CONDITIONS[name]], [100])}

    three = {"iocp_margin", "turned_bodies", "idle_continues"}
    main = settings("main")
    assert main["mpcbuilder"].builder["iocp_margin"] == 1.0  # only LVLM-MPCBuilder's iOCP
    assert "iocp_margin" not in main["direct"].builder
    for m in ("mpcbuilder", "direct"):
        assert main[m].builder["turned_bodies"] is True
        assert main[m].builder["idle_continues"] is True  # both request through the builder
    b = make_builder(main["mpcbuilder"])
    assert float(b.switcher.weights["margin"]) == 1.0 and b.assigner.vehicles.heading == "theta"
    assert b.idle_continues and make_builder(main["direct"]).idle_continues
    # the default before all three: no key of any, so its rows are those measured as main
    before = settings("previous_default")
    for m in ("mpcbuilder", "direct"):
        assert not three & set(before[m].builder)
        assert before[m].key != main[m].key
    b = make_builder(before["mpcbuilder"])
    assert b.switcher.weights.shape == (2,) and b.assigner.vehicles.heading is None
    assert not b.idle_continues
    # each alone, as measured before; all three together is main
    for name, key in (("iocp_margin", "iocp_margin"), ("idle_continues", "idle_continues")):
        (alone,) = settings(name).values()  # no direct method
        assert three & set(alone.builder) == {key}, name
    turned = settings("turned_bodies")
    assert three & set(turned["direct"].builder) == {"turned_bodies"}
    pair = settings("turned_margin")["mpcbuilder"]
    assert three & set(pair.builder) == {"iocp_margin", "turned_bodies"}
    assert settings("turned_margin_idle")["mpcbuilder"].key == main["mpcbuilder"].key
    # Table I literally: neither Table I departure; IDLE continuing is not a Table I form
    literal = settings("literal")["mpcbuilder"]
    assert three & set(literal.builder) == {"idle_continues"}
    args = paper_table.parse_args(["--previous-default", "--iocp-margin", "--turned-margin-idle"])
    conditions = paper_table.conditions_for(args)
    names = [c.name for c in conditions]
    assert names[0] == "main" and set(names) == {
        "main",
        "previous_default",
        "iocp_margin",
        "turned_margin_idle",
    }
    # turned_margin_idle is the default: not an option of its own
    assert {c.name for c in option_conditions(conditions)} == {"previous_default", "iocp_margin"}


def test_the_abort_option_reaches_lvlm_mpcbuilder_only():
    from benchmarks.experiment.factories import make_builder
    from benchmarks.experiment.options_report import option_conditions

    main = episode_specs([CONDITIONS["main"]], [100])[0]
    assert "abort_solves_keep" not in main.builder and not make_builder(main).abort_solves_keep
    (solved,) = episode_specs([CONDITIONS["abort_solved"]], [100])  # no direct method
    assert solved.method == "mpcbuilder" and solved.builder["abort_solves_keep"] is True
    assert solved.key != main.key and make_builder(solved).abort_solves_keep
    (both,) = episode_specs([CONDITIONS["braking_abort"]], [100])
    b = make_builder(both)
    assert b.abort_solves_keep and b.assigner.engage_at_safe_distance
    assert float(b.assigner.adaptive_cruise.leader_decel) == 4.0
    conditions = [CONDITIONS[c] for c in ("main", "no_iocp", "abort_solved", "braking_abort")]
    assert [c.name for c in option_conditions(conditions)] == ["abort_solved", "braking_abort"]
    args = paper_table.parse_args(["--abort-solved", "--braking-abort"])
    names = [c.name for c in paper_table.conditions_for(args)]
    assert names == ["main", "abort_solved", "braking_abort"]


def test_the_experiment_s_n_max_is_the_highway_builder_s():
    from mpcbuilder.driving.envs.highway_setup import HIGHWAY_N_MAX, highway_builder

    assert CONDITIONS["main"].n_max == HIGHWAY_N_MAX == highway_builder(num_samples=8).n_max


def test_full_flag_asks_for_every_ablation():
    args = paper_table.parse_args(["--full"])
    names = [c.name for c in paper_table.conditions_for(args)]
    assert names[:3] == ["main", "no_safety", "no_iocp"]
    assert names[3:] == [f"reckless_{r:g}" for r in RECKLESSNESS_SWEEP]
    with pytest.raises(SystemExit):
        paper_table.parse_args(["--recklessness-sweep", "--planner", "openai"])


def test_episode_timeout_and_retry_options():
    timeout = paper_table._episode_timeout
    assert timeout(paper_table.parse_args([])) == 600.0
    assert timeout(paper_table.parse_args(["--planner", "local"])) == 3600.0
    assert timeout(paper_table.parse_args(["--episode-timeout", "90"])) == 90.0
    assert timeout(paper_table.parse_args(["--episode-timeout", "0"])) is None
    assert paper_table.parse_args(["--retry-failed"]).retry_failed
    assert not paper_table.parse_args([]).retry_failed


# -- statistics ----------------------------------------------------------------------------


def test_wilson_at_zero_and_at_n():
    z2 = 1.959963984540054**2
    assert wilson(0, 30) == pytest.approx((0.0, 0.0, z2 / (30 + z2)))
    assert wilson(30, 30) == pytest.approx((1.0, 30 / (30 + z2), 1.0))
    assert wilson(0, 20)[2] == pytest.approx(0.1611, abs=1e-4)  # Newcombe (1998)
    assert all(math.isnan(v) for v in wilson(0, 0))
    with pytest.raises(ValueError):
        wilson(3, 2)


def test_wilson_textbook_cases():
    # Newcombe, Statistics in Medicine 17 (1998), Table I, method 3.
    assert wilson(81, 263) == pytest.approx((81 / 263, 0.2553, 0.3662), abs=1e-4)
    assert wilson(15, 148) == pytest.approx((15 / 148, 0.0624, 0.1605), abs=1e-4)
    assert wilson(1, 29)[1:] == pytest.approx((0.0061, 0.1718), abs=1e-4)
    # A wider interval for a higher confidence.
    assert wilson(81, 263, 0.99)[1] < wilson(81, 263)[1]


def test_bootstrap_contains_the_mean_and_is_deterministic():
    x = np.random.default_rng(0).normal(700.0, 80.0, size=30)
    est, lo, hi = bootstrap_ci(x)
    assert est == pytest.approx(x.mean())
    assert lo < est < hi
    # ≈ the normal interval of the mean: ±1.96 s / √n.
    half = 1.96 * x.std(ddof=1) / math.sqrt(x.size)
    assert (hi - lo) / 2 == pytest.approx(half, rel=0.15)
    assert bootstrap_ci(x) == (est, lo, hi)
    assert bootstrap_ci(x, seed=1) != (est, lo, hi)  # the seed is what fixes it
    assert bootstrap_ci([5.0]) == (5.0, 5.0, 5.0)
    assert bootstrap_ci([1.0, math.inf, 3.0])[0] == 2.0  # non-finite values dropped
    assert all(math.isnan(v) for v in bootstrap_ci([]))
    med, lo, hi = bootstrap_ci(x, np.median)  # any statistic, vectorised or not
    assert med == pytest.approx(np.median(x)) and lo < med < hi
    assert bootstrap_ci(x, lambda v: float(np.max(v)))[2] == pytest.approx(x.max())
