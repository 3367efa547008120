"""Real, unscripted decisions of a language model, replayed bit for bit with no server.

``tests/data/smollm2/<machine>/`` holds what SmolLM2-135M-Instruct (the local planner's
default model, served by llama.cpp on 127.0.0.1) answered in two 15 s episodes on seed 101
(the ego starts in lane 2): LVLM-MPCBuilder and LVLM2MPC, recorded with

    python benchmarks/paper_table.py --planner local --seeds 101 \\
        --methods mpcbuilder direct --steps 300 --record tests/data/smollm2/<machine> \\
        --out runs/smollm2_short --workers 1 --minimal-warmup

and the episodes' rows (``episodes.jsonl``, copied from ``--out``) as that run wrote them.
``<machine>`` is :func:`machine_tag` (CPU vendor and vector ISA): XLA:CPU compiles for
the CPU it runs on, and its float results differ in the last bits between an AVX-512
Intel and an AVX2 AMD core, and in closed loop such a difference grows until an
observation in a prompt rounds the other way: another prompt (the Intel recording misses
on the AMD machine). The same machine class reproduces its recording bit for
bit; a machine with none skips (the reason says how to record one). Replaying asks the
recording for every prompt: a prompt that differs in one character (one observation off
by 0.05 m, one token of the memory) is not in it, and the replay stops with
``ReplayMissError``. So a replay that finishes has reproduced every decision, and its
outcomes must be the recorded ones.

What the model did there (the rows): it asked for LANE_LEFT at every decision. LVLM2MPC
executed two lane changes into traffic and collided 3.6 s in (3.45 s in the AMD
recording); LVLM-MPCBuilder (n_max = 100,
the lesser-evil rule; re-recorded when those became the highway defaults) assisted one
request, rejected one, aborted one lane change that turned infeasible, and drove the 15 s
without contact. The recordings predate the braking-leader ACC's becoming the default, so
they are replayed with the builder they were made with (:data:`RECORDED`: a constant-speed
leader, the keep-out region blind to heading, no iOCP margin, IDLE keeping the lane);
the Intel one cannot be made again on the AMD machines of later sessions.
"""

from __future__ import annotations

import json
import platform
from pathlib import Path

import pytest

pytest.importorskip("highway_env")

import dataclasses  # noqa: E402

from benchmarks.experiment.conditions import MAIN, PREVIOUS_OPTIONS, episode_specs  # noqa: E402
from benchmarks.experiment.planner_choice import PlannerChoice  # noqa: E402
from benchmarks.experiment.runner import RunSettings, run_spec  # noqa: E402

RECORDINGS = Path(__file__).resolve().parents[1] / "data" / "smollm2"
#: The condition the recordings were made in: main with the ACC it had then.
RECORDED = dataclasses.replace(
    MAIN,
    leader_decel=0.0,
    engage_at_safe_distance=False,
    **PREVIOUS_OPTIONS,  # and the keep-out region, iOCP and IDLE before commit 6541000
)


def machine_tag() -> str:
    """``<vendor>-<vector ISA>`` of this CPU (``intel-avx512``, ``amd-avx2``, ...)."""
    info = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    vendor = {"GenuineIntel": "intel", "AuthenticAMD": "amd"}.get(
        next(
            (ln.split(":")[1].strip() for ln in info.splitlines() if ln.startswith("vendor_id")), ""
        ),
        platform.machine().lower() or "unknown",
    )
    flags = set(
        next((ln.split(":")[1].split() for ln in info.splitlines() if ln.startswith("flags")), [])
    )
    isa = "avx512" if "avx512f" in flags else "avx2" if "avx2" in flags else "other"
    return f"{vendor}-{isa}"


OUTCOMES = (
    "success",
    "collision",
    "steps",
    "planning_steps",
    "planner_commands",
    "planner_fallbacks",
    "lane_change_decisions",
    "unsafe_lane_change_decisions",
    "lane_changes_executed",
    "safe_lane_changes",
    "assisted",
    "rejected",
    "refused",
    "aborted",
)


def test_the_machine_tags_of_the_recordings():
    tags = sorted(p.name for p in RECORDINGS.iterdir() if p.is_dir())
    assert tags == ["amd-avx2", "intel-avx512"]
    for tag in tags:
        rows = (RECORDINGS / tag / "episodes.jsonl").read_text().splitlines()
        assert {json.loads(r)["method"] for r in rows} == {"mpcbuilder", "direct"}


def test_recorded_real_model_decisions_replay_bit_for_bit():
    tag = machine_tag()
    DATA = RECORDINGS / tag
    if not DATA.is_dir():
        pytest.skip(
            f"machine: no SmolLM2 recording for this CPU ({tag}): XLA:CPU's floats differ "
            "by CPU; record one with the command in this module's docstring"
        )
    recorded = {}
    for line in (DATA / "episodes.jsonl").read_text().splitlines():
        row = json.loads(line)
        recorded[row["method"]] = row
    assert {r["planner"]["model"] for r in recorded.values()} == {"smollm2"}
    choice = PlannerChoice(kind="replay", model="smollm2", vision=False, recording_dir=str(DATA))
    specs = episode_specs([RECORDED], [101], ["mpcbuilder", "direct"], 300, choice, 1024)
    for spec in specs:  # the builder the recording was made with, setting for setting
        assert spec.builder == recorded[spec.method]["builder"], spec.method
    # In this process, unpinned: the recording was made in a worker pinned to one core,
    # and the replay reproduces it all the same (XLA:CPU's results do not depend on its
    # thread count here), without the cost of spawning a worker.
    settings = RunSettings(warmup="minimal", code="replay-test", pin_cores=False)
    replayed = {spec.method: run_spec(spec, settings) for spec in specs}
    assert set(replayed) == {"mpcbuilder", "direct"}
    for method, row in replayed.items():
        want = recorded[method]
        assert {k: row[k] for k in OUTCOMES} == {k: want[k] for k in OUTCOMES}, method
        assert row["travel_distance_m"] == pytest.approx(want["travel_distance_m"], abs=1e-3)
        assert row["planner_prompt_tokens"] == want["planner_prompt_tokens"]
    # The claim the recording carries: the switcher kept the poor decisions safe.
    assert recorded["direct"]["collision"] and not recorded["mpcbuilder"]["collision"]
