"""Reading the task command out of an LVLM reply, without a second LLM call.

The planner asks for ``{"reasoning": ..., "command": ...}``, through ``response_format``
when the server supports it (:func:`response_format`). Replies still come in code fences,
with trailing prose, as broken JSON or as prose with the command buried in it;
:func:`parse_reply` accepts all of these when the command is unambiguous, and raises
:class:`ReplyError` with a ``kind`` otherwise. It never guesses between two commands.
"""

from __future__ import annotations

import dataclasses
import json
import re
from collections.abc import Sequence
from typing import Any, Literal

from mpcbuilder.driving.commands import MPC_COMMANDS, Command

#: ``response_format`` modes: a strict JSON schema, any JSON object, or none (prompt only).
StructuredOutput = Literal["json_schema", "json_object"] | None
#: How :func:`parse_reply` read the command: a JSON object, a ``"command": "X"`` field of
#: broken JSON, a marked command in prose ("decision: X"), or the only command name there.
ReplySource = Literal["json", "json_field", "marker", "token"]
#: The sources that mean the reply was prose, not JSON.
PROSE_SOURCES: frozenset[str] = frozenset({"marker", "token"})

_CONTROL = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x9f]")
_ANSI = re.compile(r"\x1b\[[0-?]*[ -/]*[@-~]")
_ALL_NAMES = "|".join(sorted((c.value for c in Command), key=len, reverse=True))
_TOKEN = re.compile(rf"\b({_ALL_NAMES})\b")
# "command": "X" in JSON too broken to decode.
_JSON_FIELD = re.compile(r'"command"\s*:\s*"([^"\n]{0,64})"', re.IGNORECASE)
# "Final decision: X", "command is **X**", "Answer = `X`" in prose.
_MARKER = re.compile(
    rf"\b(?:command|decision|action|answer|choice)\b[^A-Za-z0-9\n]{{0,6}}(?:is\s+)?[*`\"']*\s*({_ALL_NAMES})\b",
    re.IGNORECASE,
)


class ReplyError(ValueError):
    """The reply holds no usable command.

    Attributes:
      kind: ``"empty"``, ``"malformed"``, ``"unknown_command"``, ``"ambiguous"`` or
        ``"hostile"`` (oversized or otherwise not a reply to act on).
    """

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


@dataclasses.dataclass(frozen=True)
class Reply:
    """A parsed reply.

    Attributes:
      command: the command.
      reasoning: the model's reasoning (sanitised).
      source: how the command was read (see :data:`ReplySource`); ``"marker"`` or
        ``"token"`` from a server asked for JSON means it ignored ``response_format``.
    """

    command: Command
    reasoning: str
    source: ReplySource = "json"


def sanitize(text: str, limit: int) -> str:
    """Drop ANSI escapes and control characters (keeping newlines and tabs), truncate.

    Example:
      >>> sanitize("ok\\x1b[31m red\\x00", 100)
      'ok red'
    """
    text = _CONTROL.sub("", _ANSI.sub("", text))
    return text if len(text) <= limit else text[: limit - 1] + "…"


def response_format(
    mode: StructuredOutput, commands: Sequence[Command] = MPC_COMMANDS
) -> dict | None:
    """The ``response_format`` request field for ``mode``, or None.

    Example:
      >>> response_format("json_schema")["json_schema"]["schema"]["properties"]["command"]["enum"]
      ['LANE_LEFT', 'IDLE', 'LANE_RIGHT']
    """
    if mode is None:
        return None
    if mode == "json_object":
        return {"type": "json_object"}
    if mode != "json_schema":
        raise ValueError(f"unknown structured-output mode {mode!r}")
    schema = {
        "type": "object",
        "properties": {
            "reasoning": {"type": "string"},
            "command": {"type": "string", "enum": [c.value for c in commands]},
        },
        "required": ["reasoning", "command"],
        "additionalProperties": False,
    }
    return {
        "type": "json_schema",
        "json_schema": {"name": "task_command", "strict": True, "schema": schema},
    }


def _json_objects(text: str) -> list[dict[str, Any]]:
    """Top-level JSON objects anywhere in ``text`` (code fences and prose around them)."""
    decoder, found, i = json.JSONDecoder(), [], text.find("{")
    while i != -1:
        try:
            obj, end = decoder.raw_decode(text, i)
        except json.JSONDecodeError:
            i = text.find("{", i + 1)
            continue
        if isinstance(obj, dict):
            found.append(obj)
        i = text.find("{", end)
    return found


def _to_command(name: str, allowed: Sequence[Command]) -> Command:
    normal = re.sub(r"[\s\-]+", "_", name.strip().strip("`*'\"").strip())
    try:
        command = Command.parse(normal)
    except ValueError:
        raise ReplyError("unknown_command", f"unknown command {name[:64]!r}") from None
    if command not in allowed:
        raise ReplyError(
            "unknown_command",
            f"command {command.value} is not one of {[c.value for c in allowed]}",
        )
    return command


def _one(names: list[str], where: str, allowed: Sequence[Command]) -> Command:
    commands = {_to_command(n, allowed) for n in names}
    if len(commands) > 1:
        listed = sorted(c.value for c in commands)
        raise ReplyError("ambiguous", f"conflicting commands {listed} in {where}")
    return commands.pop()


def parse_reply(
    text: str | None,
    allowed: Sequence[Command] = MPC_COMMANDS,
    *,
    max_chars: int = 20_000,
    reasoning_chars: int = 2_000,
) -> Reply:
    """Parse an LVLM reply into a command and its reasoning.

    Tried in order: JSON objects with a ``"command"`` key anywhere in the text; a
    ``"command": "X"`` field in JSON too broken to decode; a marked command in prose
    ("decision: X", the last one wins); the only command name written in capitals.

    Args:
      text: the reply's content.
      allowed: the commands the planner may return.
      max_chars: longer replies are refused as hostile (nothing sane is that long).
      reasoning_chars: the reasoning is cut to this length.

    Returns:
      The :class:`Reply`, its ``source`` saying which of these read it.

    Raises:
      ReplyError: when no single allowed command can be read.

    Example:
      >>> parse_reply('```json\\n{"reasoning": "left is free", "command": "LANE_LEFT"}\\n```')
      Reply(command=<Command.LANE_LEFT: 'LANE_LEFT'>, reasoning='left is free', source='json')
      >>> parse_reply("The right lane is free. Decision: LANE_RIGHT").source
      'marker'
    """
    if text is None or not text.strip():
        raise ReplyError("empty", "empty reply")
    if len(text) > max_chars:
        raise ReplyError("hostile", f"reply of {len(text)} characters exceeds {max_chars}")
    clean = sanitize(text, max_chars)

    objects = [o for o in _json_objects(clean) if "command" in o]
    if objects:
        names = [o["command"] for o in objects]
        if not all(isinstance(n, str) for n in names):
            raise ReplyError("malformed", "the JSON 'command' field is not a string")
        command = _one(names, "the JSON reply", allowed)
        reasoning = next(
            (o["reasoning"] for o in objects if isinstance(o.get("reasoning"), str)), ""
        )
        return Reply(command, sanitize(reasoning, reasoning_chars).strip(), "json")

    fields = _JSON_FIELD.findall(clean)
    if fields:
        command = _one(fields, "the reply's command fields", allowed)
        return Reply(command, _prose(clean, reasoning_chars), "json_field")

    marked = _MARKER.findall(clean)
    if marked:
        return Reply(_to_command(marked[-1], allowed), _prose(clean, reasoning_chars), "marker")

    tokens = _TOKEN.findall(clean)
    if tokens:
        command = _one(tokens, "the reply's prose", allowed)
        return Reply(command, _prose(clean, reasoning_chars), "token")
    raise ReplyError("malformed", "no command in the reply")


def _prose(text: str, limit: int) -> str:
    return sanitize(text, limit).strip()
