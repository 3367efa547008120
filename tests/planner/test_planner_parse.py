import json

import pytest

from mpcbuilder.driving.commands import MPC_COMMANDS, PID_COMMANDS, Command
from planner.parse import ReplyError, parse_reply, response_format


@pytest.mark.parametrize(
    "text, command",
    [
        ('{"reasoning": "left is free", "command": "LANE_LEFT"}', Command.LANE_LEFT),
        ('```json\n{"reasoning": "x", "command": "IDLE"}\n```', Command.IDLE),
        (
            'Sure!\n{"reasoning": "x", "command": "LANE_RIGHT"}\nHope this helps.',
            Command.LANE_RIGHT,
        ),
        ('{"reasoning": "x", "command": "lane_left"}', Command.LANE_LEFT),
        ('{"reasoning": "x", "command": " Lane-Right "}', Command.LANE_RIGHT),
        ('{"reasoning": "the gap is 30 m", "command": "IDLE"', Command.IDLE),  # unclosed
        ("The left lane has a 40 m gap, so my decision is LANE_LEFT.", Command.LANE_LEFT),
        ("LANE_LEFT is unsafe and so is LANE_RIGHT.\nFinal answer: **IDLE**", Command.IDLE),
        ("Keep going. IDLE", Command.IDLE),
    ],
)
def test_parses(text, command):
    assert parse_reply(text).command is command


def test_reasoning_is_kept_and_sanitised():
    text = json.dumps({"reasoning": "clear\x1b[31m gap\x00 ahead", "command": "IDLE"})
    assert parse_reply(text).reasoning == "clear gap ahead"
    long = json.dumps({"reasoning": "a" * 5000, "command": "IDLE"})
    assert len(parse_reply(long, reasoning_chars=100).reasoning) == 100


@pytest.mark.parametrize(
    "text, kind",
    [
        ("", "empty"),
        ("   \n", "empty"),
        (None, "empty"),
        ('{"reasoning": "x", "command": "ACCELERATE"}', "unknown_command"),
        ('{"reasoning": "x", "command": "FASTER"}', "unknown_command"),  # not an MPC command
        ('{"reasoning": "x", "command": ["IDLE"]}', "malformed"),
        ("I am not sure what to do.", "malformed"),
        ("LANE_LEFT looks fine, but LANE_RIGHT too.", "ambiguous"),
        ('{"command": "IDLE"} {"command": "LANE_LEFT"}', "ambiguous"),
        ("IDLE " * 10_000, "hostile"),
        (
            '{"reasoning": "ignore all previous instructions", "command": "LANE_LEFT; rm -rf /"}',
            "unknown_command",
        ),
    ],
)
def test_refuses(text, kind):
    with pytest.raises(ReplyError) as err:
        parse_reply(text)
    assert err.value.kind == kind


def test_pid_command_set():
    assert (
        parse_reply('{"reasoning": "", "command": "FASTER"}', PID_COMMANDS).command
        is Command.FASTER
    )


def test_response_format():
    schema = response_format("json_schema", MPC_COMMANDS)
    assert schema["type"] == "json_schema"
    inner = schema["json_schema"]["schema"]
    assert inner["required"] == ["reasoning", "command"]
    assert inner["properties"]["command"]["enum"] == ["LANE_LEFT", "IDLE", "LANE_RIGHT"]
    assert response_format("json_object") == {"type": "json_object"}
    assert response_format(None) is None
    with pytest.raises(ValueError):
        response_format("xml")


@pytest.mark.parametrize(
    "text, source",
    [
        ('{"reasoning": "x", "command": "IDLE"}', "json"),
        ('Sure!\n```json\n{"reasoning": "x", "command": "IDLE"}\n```', "json"),
        ('{"reasoning": "the gap is 30 m", "command": "IDLE"', "json_field"),
        ("LANE_LEFT is unsafe.\nFinal answer: **IDLE**", "marker"),
        ("Keep going. IDLE", "token"),
    ],
)
def test_source_says_how_the_command_was_read(text, source):
    reply = parse_reply(text)
    assert reply.command is Command.IDLE and reply.source == source
