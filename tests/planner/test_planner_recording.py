import base64
import json
import threading

import numpy as np
import pytest
from chat_server import answer, close, reasoning_model, stall, status, text, text_only_model

from planner.client import ChatError, ReplayMissError
from planner.factory import make_planner
from planner.lvlm import LVLMPlanner
from planner.png import encode_png
from planner.prompt import PromptBuilder
from planner.recording import RecordingClient, ReplayClient, ReplayPlanner, request_key


def png_url(image, level=6):
    return "data:image/png;base64," + base64.b64encode(encode_png(image, level=level)).decode()


def image_message(url):
    return [
        {
            "role": "user",
            "content": [
                {"type": "text", "text": "hi"},
                {"type": "image_url", "image_url": {"url": url}},
            ],
        }
    ]


def test_key_covers_model_params_format_and_pixels():
    image = np.zeros((4, 6, 3), np.uint8)
    base = request_key({"model": "m", "temperature": 0.0}, image_message(png_url(image)))
    assert base == request_key({"temperature": 0.0, "model": "m"}, image_message(png_url(image)))
    assert base == request_key({"model": "m", "temperature": 0.0}, image_message(png_url(image, 9)))
    other = image.copy()
    other[1, 2, 0] = 1
    assert base != request_key({"model": "m", "temperature": 0.0}, image_message(png_url(other)))
    assert base != request_key({"model": "m", "temperature": 0.5}, image_message(png_url(image)))
    assert base != request_key({"model": "n", "temperature": 0.0}, image_message(png_url(image)))
    assert base != request_key(
        {"model": "m", "temperature": 0.0}, image_message(png_url(image)), {"type": "json_object"}
    )


def run_episode(planner, observation, steps):
    return [planner.plan(observation(float(t), seed=t), None) for t in range(steps)]


SCRIPT = [
    answer("LANE_LEFT", "the left lane is free"),
    text("Traffic ahead is slow.\nDecision: IDLE"),
    stall(10),  # the 0.4 s deadline passes
    answer("SIDEWAYS"),
    status(429, retry_after="0"),
    answer("LANE_RIGHT", "right lane open"),
    answer("IDLE", "settle"),
]


def test_record_then_replay_reproduces_the_episode(
    chat_server, make_client, observation, tmp_path, api_key
):
    path = tmp_path / "runs" / "episode.jsonl"
    chat_server.script(*SCRIPT)
    recorder = RecordingClient(make_client(), path)
    recorded = run_episode(LVLMPlanner(recorder, deadline_s=0.4), observation, 6)
    assert [d.fallback for d in recorded] == [False, False, True, True, False, False]

    chat_server.stop()  # the replay is offline
    replayed = run_episode(ReplayPlanner(path), observation, 6)
    for a, b in zip(recorded, replayed, strict=True):
        assert (a.command, a.rationale, a.fallback) == (b.command, b.rationale, b.fallback)
        assert a.info["failure"] == b.info["failure"]
        assert (a.info["retries"], a.info["prompt_tokens"]) == (
            b.info["retries"],
            b.info["prompt_tokens"],
        )
    assert all(d.info["replayed"] for d in replayed if d.info["failure"] != "timeout")

    content = path.read_text()
    assert api_key not in content and "Authorization" not in content and "Bearer" not in content
    records = [json.loads(line) for line in content.splitlines()]
    assert len(records) == 6 and "error" in records[2] and records[2]["error"]["kind"] == "timeout"
    assert records[0]["response"]["content"] == json.dumps(
        {"reasoning": "the left lane is free", "command": "LANE_LEFT"}
    )
    # Images are stored as their digest unless asked for.
    assert records[0]["messages"][1]["content"][1]["image"].startswith("png-pixels:")


def test_replay_miss_names_the_key(chat_server, make_client, observation, tmp_path):
    path = tmp_path / "rec.jsonl"
    run_episode(LVLMPlanner(RecordingClient(make_client(), path)), observation, 2)
    replay = ReplayPlanner(path)
    run_episode(replay, observation, 2)
    with pytest.raises(ReplayMissError) as err:
        replay.plan(observation(99.0), None)
    assert err.value.key in str(err.value) and str(path) in str(err.value)
    # A different prompt option misses at the first request.
    with pytest.raises(ReplayMissError):
        ReplayPlanner(path, prompt=PromptBuilder(safety=False)).plan(observation(0.0, seed=0), None)


def test_replay_serves_duplicates_in_order(chat_server, make_client, tmp_path):
    path = tmp_path / "rec.jsonl"
    chat_server.script(text("one"), text("two"), status(401))
    recorder = RecordingClient(make_client(), path, store_images=True)
    messages = image_message(png_url(np.ones((2, 2, 3), np.uint8)))
    recorder.complete(messages)
    recorder.complete(messages)
    with pytest.raises(ChatError):
        recorder.complete(messages, response_format={"type": "json_object"})
    assert json.loads(path.read_text().splitlines()[0])["messages"] == messages
    replay = ReplayClient(path)
    assert len(replay) == 3 and replay.params["model"] == "test-model"
    assert [replay.complete(messages).content for _ in range(3)] == ["one", "two", "two"]
    with pytest.raises(ChatError) as err:
        replay.complete(messages, response_format={"type": "json_object"})
    assert err.value.status == 401


def test_replay_needs_a_model_when_the_file_has_several(chat_server, make_client, tmp_path):
    path = tmp_path / "rec.jsonl"
    messages = [{"role": "user", "content": "hi"}]
    RecordingClient(make_client(), path).complete(messages)
    RecordingClient(make_client(temperature=0.7), path).complete(messages)
    with pytest.raises(ValueError, match="pass model="):
        ReplayClient(path)
    with pytest.raises(FileNotFoundError):
        ReplayClient(tmp_path / "missing.jsonl")


def test_make_planner_record_and_replay(chat_server, api_key, observation, tmp_path):
    path = tmp_path / "rec.jsonl"
    chat_server.script(answer("LANE_LEFT"), answer("IDLE"))
    live = make_planner(
        "openai",
        base_url=chat_server.base_url,
        model="test-model",
        api_key_env="MPCBUILDER_TEST_API_KEY",
        trust_env=False,
        record=path,
        safety=False,
    )
    commands = [d.command for d in run_episode(live, observation, 2)]
    replay = make_planner("replay", recording=path, safety=False)
    assert [d.command for d in run_episode(replay, observation, 2)] == commands


def test_attempts_are_recorded_for_answers_and_errors(chat_server, make_client, tmp_path, api_key):
    path = tmp_path / "rec.jsonl"
    chat_server.script(
        status(500, message=f"overloaded, {api_key}"),
        close(),
        text("LANE_LEFT " * 1000, finish_reason="length"),  # a runaway reply
        status(503),
        stall(10),  # then the deadline passes
    )
    recorder = RecordingClient(make_client(deadline_s=0.5), path)
    messages = [{"role": "user", "content": "hi"}]
    runaway = recorder.complete(messages)
    with pytest.raises(ChatError) as err:
        recorder.complete(messages, response_format={"type": "json_object"})
    assert err.value.kind == "timeout"
    content = path.read_text()
    assert api_key not in content
    answered, timed_out = (json.loads(line) for line in content.splitlines())
    assert answered["v"] == 2
    assert [(a["status"], a["error"]) for a in answered["attempts"]] == [
        (500, "http"),
        (None, "connection"),
        (200, None),
    ]
    assert "overloaded, ***" in answered["attempts"][0]["text"]
    body = answered["attempts"][2]["text"]
    assert body.startswith('{"id"') and "LANE_LEFT" in body and len(body) < 4100
    assert [(a["status"], a["error"]) for a in timed_out["attempts"]] == [
        (503, "http"),
        (None, "timeout"),
    ]
    assert timed_out["attempts"][1]["elapsed_s"] > 0.3

    replay = ReplayClient(path)
    again = replay.complete(messages)
    assert (again.content, again.finish_reason) == (runaway.content, "length")
    assert again.attempts == runaway.attempts
    with pytest.raises(ChatError) as replayed:
        replay.complete(messages, response_format={"type": "json_object"})
    assert str(replayed.value) == str(err.value)
    assert [a.error for a in replayed.value.attempts] == ["http", "timeout"]


def test_recordings_without_attempts_still_replay(chat_server, make_client, observation, tmp_path):
    path = tmp_path / "rec.jsonl"
    chat_server.script(text("plain"), answer("LANE_LEFT"), status(401), answer("IDLE"))
    recorder = RecordingClient(make_client(), path)
    plain = [{"role": "user", "content": "hi"}]
    recorder.complete(plain)
    recorded = run_episode(LVLMPlanner(recorder), observation, 3)
    old = tmp_path / "old.jsonl"
    lines = []
    for line in path.read_text().splitlines():  # as version 1 wrote them
        record = json.loads(line)
        del record["attempts"]
        record["v"] = 1
        lines.append(json.dumps(record))
    old.write_text("\n".join(lines) + "\n")
    replayed = run_episode(ReplayPlanner(old), observation, 3)
    assert [(d.command, d.rationale, d.fallback) for d in replayed] == [
        (d.command, d.rationale, d.fallback) for d in recorded
    ]
    again = ReplayClient(old).complete(plain)
    assert (again.content, again.attempts) == ("plain", ())


def test_a_reasoning_model_is_recorded_with_what_was_sent(
    chat_server, make_client, observation, tmp_path
):
    path = tmp_path / "rec.jsonl"
    chat_server.default = reasoning_model(answer("LANE_LEFT"))
    recorded = run_episode(LVLMPlanner(RecordingClient(make_client(), path)), observation, 2)
    assert not any(d.fallback for d in recorded)
    records = [json.loads(line) for line in path.read_text().splitlines()]
    expected = {"model": "test-model", "max_completion_tokens": 1024}
    assert [r["params"] for r in records] == [expected, expected]
    assert [len(r["attempts"]) for r in records] == [3, 1]  # two rejections, then answers
    replay = ReplayPlanner(path)
    assert replay.backend.params == expected
    replayed = run_episode(replay, observation, 2)
    assert [(d.command, d.rationale) for d in replayed] == [
        (d.command, d.rationale) for d in recorded
    ]


def test_a_text_only_server_records_and_replays(chat_server, make_client, observation, tmp_path):
    path = tmp_path / "rec.jsonl"
    chat_server.default = text_only_model(answer("LANE_RIGHT"))
    live = LVLMPlanner(RecordingClient(make_client(), path))
    recorded = run_episode(live, observation, 3)
    assert live.text_only and not any(d.fallback for d in recorded)
    records = [json.loads(line) for line in path.read_text().splitlines()]
    assert [r.get("error", {}).get("kind") for r in records] == ["unsupported", None, None, None]
    chat_server.stop()
    replay = ReplayPlanner(path)
    replayed = run_episode(replay, observation, 3)
    assert replay.text_only
    assert [(d.command, d.rationale, d.info["image"]) for d in replayed] == [
        (d.command, d.rationale, d.info["image"]) for d in recorded
    ]
    assert replay.episode_stats()["image_unsupported"] == 1


def test_close_reaches_the_client(chat_server, make_client, tmp_path):
    def loop_threads():
        return {t for t in threading.enumerate() if t.name.startswith("chat-client-")}

    before = loop_threads()
    path = tmp_path / "rec.jsonl"
    recorder = RecordingClient(make_client(), path)
    recorder.complete([{"role": "user", "content": "hi"}])
    assert len(loop_threads() - before) == 1
    recorder.close()
    assert loop_threads() - before == set()
    ReplayClient(path).close()  # nothing to close, but it has the method
