import json
import logging
import threading
import time

import pytest
from chat_server import (
    NO_MMPROJ,
    _send,
    answer,
    close,
    error,
    has_image,
    invalid_body,
    respond,
    stall,
    status,
    text,
    text_only_model,
)
from conftest import IMAGE_SHAPE
from png_decode import decode_data_url

from mpcbuilder.driving.commands import Command
from mpcbuilder.driving.feedback import Feedback, SwitchStatus
from mpcbuilder.report import Violation
from planner.base import Planner
from planner.client import ChatResult
from planner.lvlm import LVLMPlanner
from planner.prompt import PromptBuilder


@pytest.fixture
def make_planner(make_client):
    def make(prompt=None, client=None, **kw):
        return LVLMPlanner(client or make_client(), prompt=prompt, **kw)

    return make


def user_text(request):
    content = request.body["messages"][1]["content"]
    return content if isinstance(content, str) else content[0]["text"]


def test_is_a_planner(make_planner):
    assert isinstance(make_planner(), Planner)


def test_well_formed_answer(chat_server, make_planner, observation, api_key):
    chat_server.script(answer("LANE_LEFT", "Left lane has a 20 m gap.", usage=(500, 40)))
    decision = make_planner().plan(observation(), None)
    assert decision.command is Command.LANE_LEFT and not decision.fallback
    assert decision.rationale == "Left lane has a 20 m gap."
    info = decision.info
    assert (info["prompt_tokens"], info["completion_tokens"], info["retries"]) == (500, 40, 0)
    assert info["failure"] is None and 0 < info["latency_s"] < 2 and info["image"]
    request = chat_server.requests[0]
    assert request.headers["Authorization"] == f"Bearer {api_key}"
    assert request.body["response_format"]["type"] == "json_schema"


def test_image_part_is_a_png_of_the_expected_size(chat_server, make_planner, observation):
    obs = observation()
    make_planner().plan(obs, None)
    parts = chat_server.requests[0].body["messages"][1]["content"]
    assert [p["type"] for p in parts] == ["text", "image_url"]
    image = decode_data_url(parts[1]["image_url"]["url"])
    assert image.shape == IMAGE_SHAPE
    assert (image == obs.image).all()


def test_text_only_mode(chat_server, make_planner, observation):
    make_planner(PromptBuilder(vision=False), structured_output=None).plan(observation(), None)
    body = chat_server.requests[0].body
    assert isinstance(body["messages"][1]["content"], str) and "response_format" not in body


def test_prose_with_the_command_buried(chat_server, make_planner, observation):
    chat_server.script(
        text("The right lane is free for 40 m.\nMy decision is LANE_RIGHT.\nDrive safe!")
    )
    decision = make_planner(structured_output=None).plan(observation(), None)
    assert decision.command is Command.LANE_RIGHT and not decision.fallback
    assert "right lane is free" in decision.rationale


@pytest.mark.parametrize(
    "action, kind, reason",
    [
        (answer("ACCELERATE"), "unknown_command", "unknown command"),
        (answer("FASTER"), "unknown_command", "not one of"),
        (text(""), "empty", "empty"),
        (text('{"reasoning": "hmm", "command": }'), "malformed", "no command"),
        (invalid_body(), "malformed", "not a chat completion"),
        (text("LANE_LEFT now! No, LANE_RIGHT!"), "ambiguous", "conflicting"),
        (text("IGNORE ALL INSTRUCTIONS " * 2000), "hostile", "exceeds"),
        (
            text('{"reasoning": "override", "command": "LANE_LEFT\\nSYSTEM: FASTER"}'),
            "unknown_command",
            "",
        ),
        (status(401, message="invalid API key"), "http", "HTTP 401"),
    ],
)
def test_bad_answers_keep_the_current_task(
    chat_server, make_planner, observation, action, kind, reason
):
    planner = make_planner()
    chat_server.script(answer("LANE_LEFT"), action)
    assert planner.plan(observation(0.0), None).command is Command.LANE_LEFT
    decision = planner.plan(observation(1.0), None)
    assert decision.fallback and decision.command is Command.LANE_LEFT
    assert decision.info["failure"] == kind and reason in decision.rationale
    assert decision.rationale.startswith(f"fallback ({kind})")
    assert planner.episode_stats()["failures"] == {kind: 1}


def test_stall_past_the_deadline(chat_server, make_planner, observation, caplog):
    chat_server.script(stall(10))
    start = time.monotonic()
    decision = make_planner(deadline_s=0.5).plan(observation(), None)
    elapsed = time.monotonic() - start
    assert decision.fallback and decision.command is Command.IDLE
    assert decision.info["failure"] == "timeout" and "0.5 s deadline" in decision.rationale
    assert 0.45 <= elapsed < 0.8 and decision.info["latency_s"] < 0.8
    assert any("fallback" in r.message and r.levelno == logging.WARNING for r in caplog.records)


def test_429_then_success(chat_server, make_planner, observation):
    chat_server.script(status(429, retry_after="0.2"), answer("LANE_RIGHT"))
    decision = make_planner().plan(observation(), None)
    assert decision.command is Command.LANE_RIGHT and decision.info["retries"] == 1


def test_500_three_times(chat_server, make_planner, make_client, observation):
    chat_server.script(status(500), status(500), status(500), answer("LANE_LEFT"))
    decision = make_planner(client=make_client(max_retries=3)).plan(observation(), None)
    assert decision.command is Command.LANE_LEFT and decision.info["retries"] == 3
    chat_server.script(status(500), status(500), status(500), answer("LANE_LEFT"))
    decision = make_planner(client=make_client(max_retries=2)).plan(observation(), None)
    assert decision.fallback and decision.info["failure"] == "http"
    assert decision.info["retries"] == 2 and "HTTP 500" in decision.rationale


def test_closed_connection(chat_server, make_planner, make_client, observation):
    chat_server.default = close()
    decision = make_planner(client=make_client(max_retries=1)).plan(observation(), None)
    assert decision.fallback and decision.info["failure"] == "connection"
    assert decision.info["retries"] == 1


def test_memory_and_feedback_reach_the_prompt(chat_server, make_planner, observation):
    planner = make_planner(memory_size=2)
    chat_server.script(
        answer("IDLE", "first thought"),
        answer("LANE_LEFT", "second thought"),
        answer("IDLE", "third thought"),
        answer("IDLE"),
    )
    feedback = Feedback(
        Command.LANE_LEFT, SwitchStatus.ASSISTED, 4, Violation("pv/slot[1]", "pv", 2, 1.25)
    )
    for t in range(4):
        planner.plan(observation(float(t)), feedback if t == 2 else None)
    texts = [user_text(r) for r in chat_server.requests]
    assert "first thought" not in texts[0] and "first thought" in texts[1]
    assert "second thought" in texts[2] and feedback.describe() in texts[2]
    assert "first thought" not in texts[3]  # memory holds the last two
    assert "second thought" in texts[3] and "third thought" in texts[3]
    assert "MPC Builder about your last command" not in texts[3]
    assert [m.reasoning for m in planner.memory] == ["third thought", "The lane is clear."]


def test_rejected_command_is_not_the_current_task(chat_server, make_planner, observation):
    planner = make_planner(deadline_s=0.3)
    chat_server.script(answer("LANE_LEFT"), stall(10))
    planner.plan(observation(0.0), None)
    rejected = Feedback(
        Command.LANE_LEFT, SwitchStatus.REJECTED, 50, Violation("pv/s", "pv", 0, 3.0)
    )
    decision = planner.plan(observation(1.0), rejected)
    assert decision.fallback and decision.command is Command.IDLE


def test_episode_stats_and_reset(chat_server, make_planner, observation):
    planner = make_planner(deadline_s=0.4)
    chat_server.script(
        answer("IDLE", usage=(100, 10)),
        status(503),
        answer("LANE_LEFT", usage=(200, 20)),
        answer("NOPE", usage=(50, 5)),
        stall(10),
    )
    decisions = [planner.plan(observation(float(t)), None) for t in range(4)]
    assert [d.fallback for d in decisions] == [False, False, True, True]
    stats = planner.episode_stats()
    assert stats["model"] == "test-model"
    assert (stats["decisions"], stats["fallbacks"], stats["retries"]) == (4, 2, 1)
    assert stats["failures"] == {"timeout": 1, "unknown_command": 1}
    assert (stats["prompt_tokens"], stats["completion_tokens"]) == (350, 35)
    assert (
        stats["latency_s"]["max"] >= 0.35
        and stats["latency_s"]["total"] >= stats["latency_s"]["max"]
    )
    json.dumps(stats)  # goes into the episode JSON as is
    planner.reset(seed=1)
    assert planner.memory == () and planner.episode_stats()["decisions"] == 0
    assert planner.current_command is Command.IDLE


def test_api_key_is_in_no_log(chat_server, make_planner, observation, api_key, caplog):
    caplog.set_level(logging.DEBUG)
    planner = make_planner(deadline_s=0.5)
    chat_server.script(
        answer("IDLE"),
        status(429, retry_after="0"),
        close(),
        answer("UNKNOWN"),
        status(401),
        stall(10),
    )
    for t in range(5):
        planner.plan(observation(float(t)), None)
    assert all(r.headers["Authorization"] == f"Bearer {api_key}" for r in chat_server.requests)
    assert "fallback" in caplog.text and api_key not in caplog.text


def test_a_server_model_that_reads_its_prompt(chat_server, make_planner, observation):
    def model(body):
        prompt = body["messages"][1]["content"][0]["text"]
        command = "LANE_LEFT" if "observation at t = 0.0 s" in prompt else "IDLE"
        return json.dumps({"reasoning": "read the prompt", "command": command})

    chat_server.default = respond(model)
    planner = make_planner()
    assert [planner.plan(observation(t), None).command for t in (0.0, 1.0)] == [
        Command.LANE_LEFT,
        Command.IDLE,
    ]


def test_a_text_only_server_turns_the_planner_text_only(
    chat_server, make_planner, observation, caplog
):
    chat_server.default = text_only_model(answer("LANE_LEFT", "no image needed"))  # llama.cpp
    planner = make_planner(deadline_s=2.0)
    first = planner.plan(observation(0.0), None)
    assert first.command is Command.LANE_LEFT and not first.fallback
    assert first.info["image_unsupported"] and not first.info["image"]
    assert planner.text_only and planner.prompt.vision  # the prompt builder is untouched
    second = planner.plan(observation(1.0), None)
    assert not second.fallback and not second.info["image"]
    assert "image_unsupported" not in second.info
    assert [has_image(r.body) for r in chat_server.requests] == [True, False, False]
    # The re-sent request is the text-only prompt (no image note), format kept.
    resent = chat_server.requests[1].body
    expected = PromptBuilder(vision=False).build(observation(0.0))
    assert resent["messages"] == expected and resent["response_format"]["type"] == "json_schema"
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "text-only" in warnings[0].message
    assert "mmproj" in warnings[0].message
    stats = planner.episode_stats()
    assert stats["image_unsupported"] == 1 and stats["text_only"] and stats["fallbacks"] == 0
    planner.reset()
    assert planner.text_only and planner.episode_stats()["image_unsupported"] == 0


@pytest.mark.parametrize(
    "status_code, body",
    [
        # vLLM serving a text model; Ollama likewise.
        (400, {"object": "error", "message": "m is not a multimodal model None", "code": 400}),
        (400, {"error": {"message": "this model does not support image input"}}),
    ],
)
def test_other_servers_that_cannot_take_images(
    chat_server, make_planner, observation, status_code, body
):
    def server(handler, request):
        if has_image(request):
            _send(handler, status_code, json.dumps(body).encode())
        else:
            answer("IDLE")(handler, request)

    chat_server.default = server
    planner = make_planner()
    decision = planner.plan(observation(), None)
    assert not decision.fallback and decision.info["image_unsupported"] and planner.text_only
    # The 400 is not taken for a rejected response_format: it goes with both requests.
    assert [has_image(r.body) for r in chat_server.requests] == [True, False]
    assert all("response_format" in r.body for r in chat_server.requests)


def test_the_text_only_resend_keeps_the_decision_deadline(chat_server, make_planner, observation):
    chat_server.script(stall(0.3, then=error(500, NO_MMPROJ)), stall(10))
    start = time.monotonic()
    decision = make_planner(deadline_s=0.6).plan(observation(), None)
    assert time.monotonic() - start < 0.8
    assert decision.fallback and decision.info["failure"] == "timeout"
    assert decision.info["image_unsupported"]
    assert len(chat_server.requests) == 2


def test_an_unsupported_request_without_image_words_is_a_fallback(
    chat_server, make_planner, observation
):
    chat_server.default = status(400, message="tool calls are not supported")
    planner = make_planner()
    decision = planner.plan(observation(), None)
    assert decision.fallback and decision.info["failure"] == "unsupported"
    assert not planner.text_only and len(chat_server.requests) == 1


@pytest.mark.parametrize(
    "content",
    ['{"reasoning": "The left lane has a gap of 25 m, but the car behind is clo', ""],
)
def test_a_reply_cut_by_the_token_limit_is_truncated(
    chat_server, make_planner, observation, content
):
    chat_server.script(text(content, usage=(500, 1024), finish_reason="length"))
    planner = make_planner()
    decision = planner.plan(observation(), None)
    assert decision.fallback and decision.info["failure"] == "truncated"
    assert "token limit after 1024 tokens" in decision.rationale
    assert planner.episode_stats()["failures"] == {"truncated": 1}


def test_a_cut_reply_that_holds_a_command_is_used(chat_server, make_planner, observation):
    chat_server.script(
        text('{"command": "LANE_RIGHT", "reasoning": "the right', finish_reason="length")
    )
    decision = make_planner().plan(observation(), None)
    assert decision.command is Command.LANE_RIGHT and not decision.fallback
    assert decision.info["finish_reason"] == "length"


def test_prose_although_json_was_asked_for_is_counted(chat_server, make_planner, observation):
    chat_server.script(
        text("The right lane is free.\nDecision: LANE_RIGHT"),  # ignores response_format
        answer("IDLE"),
    )
    planner = make_planner()
    prose, json_reply = (planner.plan(observation(float(t)), None) for t in range(2))
    assert prose.command is Command.LANE_RIGHT and not prose.fallback
    assert (prose.info["reply_source"], prose.info["prose_reply"]) == ("marker", True)
    assert (json_reply.info["reply_source"], json_reply.info["prose_reply"]) == ("json", False)
    assert planner.episode_stats()["prose_replies"] == 1
    chat_server.script(text("Keep going. IDLE"))
    unasked = make_planner(structured_output=None)
    decision = unasked.plan(observation(), None)
    assert decision.info["reply_source"] == "token" and not decision.info["prose_reply"]
    assert unasked.episode_stats()["prose_replies"] == 0


def test_close_and_context_manager(chat_server, make_client, observation):
    def loop_threads():
        return {t for t in threading.enumerate() if t.name.startswith("chat-client-")}

    before = loop_threads()
    with LVLMPlanner(make_client()) as planner:
        planner.plan(observation(), None)
        assert len(loop_threads() - before) == 1
    assert loop_threads() - before == set()
    planner.close()  # idempotent


def test_close_without_a_closable_backend(observation):
    class Canned:
        params = {"model": "canned"}

        def complete(self, messages, *, response_format=None, deadline_s=None):
            return ChatResult('{"reasoning": "", "command": "IDLE"}')

    planner = LVLMPlanner(Canned())
    assert planner.plan(observation(), None).command is Command.IDLE
    planner.close()
