"""benchmarks/episode_trace.py on a short real highway-env episode."""

from __future__ import annotations

import csv

import numpy as np
import pytest

pytest.importorskip("highway_env")

from benchmarks import episode_trace  # noqa: E402


@pytest.fixture(scope="module")
def seed_1085(tmp_path_factory):
    """Seed 1085's first 60 steps, traced, without rendering."""
    out = tmp_path_factory.mktemp("plain")
    episode_trace.main(["--seed", "1085", "--steps", "60", "--out", str(out)])
    return out


def test_trace_records_the_acc_leader_and_both_safety_distances(seed_1085):
    tmp_path = seed_1085
    rows = list(csv.DictReader(open(tmp_path / "trace_1085_main.csv")))
    assert (tmp_path / "trace_1085_main.png").stat().st_size > 10_000
    assert len(rows) == 60 and list(rows[0]) == list(episode_trace.COLUMNS)
    assert [int(r["step"]) for r in rows] == list(range(60))
    led = [r for r in rows if r["lead_gap"] != "nan"]
    assert led  # seed 1085's ego closes on a slower leader within 3 s
    for r in led:
        v, v_lead = float(r["v"]), float(r["lead_v"])
        closing = max(0.0, v - v_lead)
        # 10 m plus the braking distances at 4 m/s^2, worked out from the speeds recorded
        assert float(r["d_safe_constant"]) == pytest.approx(10 + closing**2 / 8, abs=2e-3)
        stopped = max(0.0, (v**2 - v_lead**2) / 8)
        assert float(r["d_safe_braking"]) == pytest.approx(10 + stopped, abs=2e-3)
    assert np.all(np.diff([float(r["t"]) for r in rows]) > 0)
    assert all(
        r["abort"] == "" and r["abort_lc_excess"] == "nan" for r in rows if not r["violation"]
    )
    ess = np.array([float(r["ess"]) for r in rows])  # MPPI with K = 1024 samples
    assert np.all((ess >= 1.0) & (ess <= 1024.0)) and np.ptp(ess) > 0


def test_the_gif_shows_the_last_seconds_and_leaves_the_episode_as_it_was(seed_1085, tmp_path):
    """--gif 1 with every 2nd step rendered keeps the last 20 / 2 = 10 of the 30 frames
    (steps 0, 2, .., 58), and the rendered episode is the same, row for row."""
    from PIL import Image

    argv = ["--seed", "1085", "--steps", "60", "--gif", "1", "--out", str(tmp_path)]
    episode_trace.main(argv)
    plain = (seed_1085 / "trace_1085_main.csv").read_text()
    assert (tmp_path / "trace_1085_main.csv").read_text() == plain
    gif = Image.open(tmp_path / "trace_1085_main.gif")
    assert gif.n_frames == 10
    assert gif.info["duration"] == pytest.approx(100, abs=1)  # 2 steps of 50 ms: real time
    frames = []
    for i in range(gif.n_frames):
        gif.seek(i)
        frames.append(np.asarray(gif.convert("RGB"), dtype=np.int16))
    # the traffic moves past the ego from frame to frame
    assert all(np.abs(a - b).mean() > 0.1 for a, b in zip(frames[:-1], frames[1:], strict=True))


def test_the_abort_test_and_the_ess_floor_are_traced(tmp_path):
    """Seed 1088, braking_abort, with MPPI's weights kept on at least 5 % of K = 1024
    samples: the lane change to the left asked at step 0 fails its check at step 1, and
    the solved plan for keeping lane 2 fails it by less, so the abort is taken."""
    argv = ["--seed", "1088", "--condition", "braking_abort", "--min-ess", "0.05"]
    episode_trace.main([*argv, "--steps", "3", "--out", str(tmp_path)])
    rows = list(csv.DictReader(open(tmp_path / "trace_1088_braking_abort_ess0.05.csv")))
    assert all(float(r["ess"]) >= 0.05 * 1024 for r in rows)
    assert [r["abort"] for r in rows] == ["", "taken", ""]
    lc, keep = float(rows[1]["abort_lc_excess"]), float(rows[1]["abort_keep_excess"])
    assert 0 < keep < lc and rows[0]["task"] == "LANE_LEFT:1" and rows[1]["task"] == "IDLE:2"
    assert rows[0]["abort_lc_excess"] == rows[2]["abort_keep_excess"] == "nan"


def test_trace_refuses_what_it_cannot_trace():
    with pytest.raises(ValueError, match="unknown condition"):
        episode_trace.trace_episode(1, condition="mian")
    with pytest.raises(ValueError, match="mpcbuilder or direct"):
        episode_trace.trace_episode(1, method="pid")
    with pytest.raises(SystemExit):
        episode_trace.main(["--seed", "1", "--leader-decel", "-1"])
    with pytest.raises(SystemExit):
        episode_trace.main(["--seed", "1", "--min-ess", "2"])
    with pytest.raises(SystemExit):
        episode_trace.main(["--seed", "1", "--gif", "0"])
    with pytest.raises(SystemExit):
        episode_trace.main(["--seed", "1", "--gif", "2", "--frame-every", "0"])
    with pytest.raises(ValueError, match="min_ess must be in"):
        episode_trace.trace_episode(1, min_ess=-0.1)
