"""A few seconds of LVLM-MPCBuilder in highway-env with the LVLM planner on a real server.

The "model" behind the chat server on 127.0.0.1 reads its prompt and answers like a
hurried driver would: LANE_LEFT once, IDLE afterwards. The test checks that the request
carries the BEV image and MPC Builder's feedback, that the car executes the command, and
that record-then-replay reproduces the episode's decisions with the server stopped.
"""

from __future__ import annotations

import base64
import json

import numpy as np
import pytest
from chat_server import respond
from conftest import KEY_ENV
from png_decode import decode_png

pytest.importorskip("highway_env")

from benchmarks.experiment.conditions import PREVIOUS_OPTIONS  # noqa: E402
from mpcbuilder.driving.envs import HighwayAdapter, HighwayConfig  # noqa: E402
from mpcbuilder.driving.envs.episode import LoopConfig, run_episode  # noqa: E402
from mpcbuilder.driving.envs.highway_setup import highway_builder  # noqa: E402
from planner import make_planner  # noqa: E402

#: 4 s: a plan at t = 0 and one after the iOCP steps plus 30 control steps (the first,
#: LANE_LEFT out of a lane whose leader is too close, goes as the lesser evil: 42 assisted
#: steps, so the second plan is at step 72).
STEPS = 80


def _model(body):
    text = json.dumps(body["messages"])
    first = "Feasibility feedback" not in text and "feasible" not in text.lower()
    command = "LANE_LEFT" if first else "IDLE"
    return json.dumps({"reasoning": f"hurry; {len(body['messages'])} messages", "command": command})


def _run(planner, seed=2):
    adapter = HighwayAdapter(HighwayConfig(render=True, initial_lane=1))
    # The default before commit 6541000, whose lesser-evil LANE_LEFT the steps above are
    # timed for (the iOCP margin assists longer: the second plan comes after step 80).
    builder = highway_builder(num_samples=256, **PREVIOUS_OPTIONS)
    log = run_episode(
        adapter, planner, builder, LoopConfig(max_steps=STEPS, image_for_planner=True), seed=seed
    )
    adapter.close()
    return log


def test_lvlm_planner_drives_highway_and_replays(chat_server, api_key, tmp_path):
    chat_server.default = respond(_model)
    recording = tmp_path / "run.jsonl"
    planner = make_planner(
        "openai",
        base_url=chat_server.base_url,
        model="test-vlm",
        api_key_env=KEY_ENV,
        timeout_s=5.0,
        deadline_s=5.0,
        trust_env=False,
        record=recording,
    )
    log = _run(planner)
    assert len(log.decisions) >= 2 and not log.crashed
    assert [d.command for d in log.decisions][0] == "LANE_LEFT"
    assert not any(d.fallback for d in log.decisions)
    assert log.decisions[0].info["prompt_tokens"] > 0
    # The request carried a PNG of the simulator's 800 x 200 BEV frame.
    first = chat_server.requests[0].body
    parts = [p for m in first["messages"] if isinstance(m["content"], list) for p in m["content"]]
    url = next(p["image_url"]["url"] for p in parts if p.get("type") == "image_url")
    pixels = decode_png(base64.b64decode(url.split(",", 1)[1]))
    assert pixels.shape == (200, 800, 3) and pixels.mean() > 20
    # The second request tells the model how MPC Builder took the first command.
    second = json.dumps(chat_server.requests[1].body["messages"])
    assert "LANE_LEFT" in second and ("feasible" in second or "assisted" in second)
    # The car went left (lane 1 -> lane 0), or MPC Builder said why not.
    y = log.arrays()["ego"][:, 1]
    assert y.min() < 2.0 or log.builder_stats["rejected"] + log.builder_stats["assisted"] > 0
    assert api_key not in recording.read_text()

    # Replay the recording with the server gone: the same decisions, bit for bit.
    chat_server.stop()
    replay = make_planner("replay", recording=recording)
    log2 = _run(replay)
    assert [(d.step, d.command, d.rationale) for d in log2.decisions] == [
        (d.step, d.command, d.rationale) for d in log.decisions
    ]
    np.testing.assert_array_equal(log2.arrays()["ego"], log.arrays()["ego"])
