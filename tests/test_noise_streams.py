"""benchmarks/noise_streams.py: one scene, several MPPI noise keys (LoopConfig.noise_key)."""

from __future__ import annotations

import pytest

pytest.importorskip("highway_env")

from benchmarks import noise_streams  # noqa: E402


def test_streams_are_other_draws_and_stream_zero_is_the_episode_seed(capsys):
    rows = noise_streams.main(
        ["--seed", "3", "--steps", "12", "--streams", "2", "--setting", "turned",
         "--num-samples", "64"]
    )  # fmt: skip
    assert [(r["method"], r["setting"], r["stream"], r["steps"]) for r in rows] == [
        ("mpcbuilder", "turned", 0, 12),
        ("mpcbuilder", "turned", 1, 12),
    ]
    # another key draws other noise: the ego's closest approach differs
    assert rows[0]["min_front_gap_m"] != rows[1]["min_front_gap_m"]
    again = noise_streams.drive(3, "turned", 0, 12, "idle", 64)
    assert again == rows[0]  # a key gives the same episode, on a new builder as on a reused one
    # stream 0 is the key an episode gets without one (its seed): the experiment's draw
    from mpcbuilder.driving import Command
    from mpcbuilder.driving.envs import HighwayAdapter, HighwayConfig
    from mpcbuilder.driving.envs.episode import LoopConfig, run_episode
    from mpcbuilder.driving.envs.highway_setup import highway_builder
    from mpcbuilder.driving.envs.metrics import summarize
    from planner import FixedPlanner

    adapter = HighwayAdapter(HighwayConfig())
    builder = highway_builder(num_samples=64, **noise_streams.SETTINGS["turned"])
    log = run_episode(adapter, FixedPlanner(Command.IDLE), builder, LoopConfig(max_steps=12), 3)
    lanes = adapter.observe(image=False).lane_centers
    adapter.close()
    assert summarize(log, lanes, 12)["min_front_gap_m"] == rows[0]["min_front_gap_m"]
    out = capsys.readouterr().out
    assert "turned: 0 of 2 streams collide" in out


def test_unknown_setting_or_method_is_refused():
    with pytest.raises(ValueError, match="setting must be one of"):
        noise_streams.drive(3, "fast", 0, 5, "idle", 64)
    with pytest.raises(ValueError, match="method must be one of"):
        noise_streams.drive(3, "default", 0, 5, "idle", 64, method="pid")


def test_the_direct_method_drives_without_the_switcher():
    row = noise_streams.drive(3, "default", 0, 4, "idle", 64, method="direct")
    assert (row["method"], row["steps"], row["collision"]) == ("direct", 4, False)
    assert not noise_streams.make_builder("default", "direct", 64).use_switcher


def test_every_setting_is_a_highway_builder():
    from mpcbuilder.driving.envs.highway_setup import highway_builder

    built = {k: highway_builder(num_samples=64, **v) for k, v in noise_streams.SETTINGS.items()}
    assert float(built["ess"].solver.params.min_ess) == pytest.approx(0.01)  # 1 % of K (float32)
    assert float(built["default"].solver.params.min_ess) == 0.0
    assert built["iterations"].solver.params.iterations == 3
    assert built["default"].solver.params.iterations == 1
    both = built["iterations_ess"].solver.params
    assert both.iterations == 3 and float(both.min_ess) == pytest.approx(0.01)
