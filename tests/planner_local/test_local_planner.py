"""The real model plans: decisions on real highway scenes, a server that dies, a drive.

The model is tiny (SmolLM2-135M): what it answers is poor, but every answer must be a
valid command or a counted fault with its reason, and the car must stay safe.
"""

from __future__ import annotations

import os
import signal
import time

import pytest
from local_helpers import process_gone

from mpcbuilder.driving.commands import MPC_COMMANDS, Command
from planner import make_planner
from planner.local import LocalBackend

pytest.importorskip("highway_env")

FAST = {"threads": 1, "n_ctx": 2048, "deadline_s": 60.0}


def _server_of(planner) -> LocalBackend:
    backend = planner.backend
    while not isinstance(backend, LocalBackend):  # a RecordingClient wraps it
        backend = backend.inner
    return backend


def test_real_decisions_on_real_scenes_and_no_server_afterwards(smollm2, highway_observations):
    planner = make_planner("local", **FAST)
    backend = _server_of(planner)
    pid = backend.server.pid
    with planner:
        decisions = [planner.plan(obs, None) for obs in highway_observations]
    for d in decisions:
        if d.fallback:
            assert d.info["failure"] and d.info["reason"], d
        else:
            assert d.command in MPC_COMMANDS and d.info["failure"] is None
            assert d.info["prompt_tokens"] > 300 and d.info["completion_tokens"] > 0
    assert sum(not d.fallback for d in decisions) >= 2, [d.rationale for d in decisions]
    stats = planner.episode_stats()
    assert stats["model"] == "smollm2" and stats["decisions"] == len(decisions)
    assert not backend.server.alive
    assert process_gone(pid)


def test_a_server_that_dies_mid_episode_gives_counted_faults(smollm2, highway_observations):
    with make_planner("local", **FAST) as planner:
        server = _server_of(planner).server
        os.kill(server.pid, signal.SIGKILL)
        deadline = time.monotonic() + 10
        while server.alive and time.monotonic() < deadline:
            time.sleep(0.02)
        start = time.monotonic()
        decision = planner.plan(highway_observations[0], None)
        assert time.monotonic() - start < 2.0  # no retries against a dead port
        assert decision.fallback and decision.command is Command.IDLE
        assert decision.info["failure"] == "connection"
        assert "exit code" in decision.info["reason"]
        assert planner.episode_stats()["failures"] == {"connection": 1}


def test_a_few_seconds_of_highway_driving_with_the_real_model(smollm2, tmp_path):
    """LVLM-MPCBuilder with SmolLM2 behind it: the episode runs, every decision is a
    command or a counted fault, nothing crashes, and the recording replays bit for bit."""
    from mpcbuilder.driving.envs import HighwayAdapter, HighwayConfig
    from mpcbuilder.driving.envs.episode import LoopConfig, run_episode
    from mpcbuilder.driving.envs.highway_setup import highway_builder

    recording = tmp_path / "smollm2.jsonl"
    adapter = HighwayAdapter(HighwayConfig(render=False))
    builder = highway_builder(num_samples=256)
    config = LoopConfig(max_steps=70)  # plans at t = 0 and after 30 and 60 steps
    with make_planner("local", record=recording, **FAST) as planner:
        log = run_episode(adapter, planner, builder, config, seed=101)
    assert len(log.decisions) >= 2 and not log.crashed and not log.offroad
    for d in log.decisions:
        assert d.command in {c.value for c in MPC_COMMANDS}
        assert d.fallback == bool(d.info.get("failure"))
    # Replayed with no server: the same decisions, in the same order, bit for bit.
    replayed = run_episode(
        adapter,
        make_planner("replay", recording=recording, vision=False),
        builder,
        config,
        seed=101,
    )
    adapter.close()
    assert [(d.step, d.command, d.rationale) for d in replayed.decisions] == [
        (d.step, d.command, d.rationale) for d in log.decisions
    ]
