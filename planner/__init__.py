"""Task planners for MPC Builder: the LVLM planner and its client, prompt and recordings.

``make_planner("openai", base_url=..., model=...)`` talks to any OpenAI-compatible vision
model; ``make_planner("local")`` runs a packaged language model on a local llama.cpp
server (:mod:`planner.local`); ``make_planner("replay", recording=FILE)`` replays a
recorded run offline.
Importing this package does not need httpx; sending a request does (the ``llm`` extra).
"""

from planner.accounting import EpisodeStats
from planner.asynchronous import AsyncPlanner
from planner.base import Decision, FixedPlanner, Planner
from planner.client import (
    Attempt,
    ChatBackend,
    ChatClient,
    ChatError,
    ChatResult,
    ReplayMissError,
)
from planner.factory import make_planner, planner_kinds, register_planner
from planner.lvlm import LVLMPlanner
from planner.parse import Reply, ReplyError, StructuredOutput, parse_reply, response_format
from planner.png import encode_png, png_data_url
from planner.prompt import D_SAFE, PAPER_INSTRUCTION, MemoryEntry, PromptBuilder, Templates
from planner.recording import RecordingClient, ReplayClient, ReplayPlanner, request_key

__all__ = [
    "D_SAFE",
    "PAPER_INSTRUCTION",
    "AsyncPlanner",
    "Attempt",
    "ChatBackend",
    "ChatClient",
    "ChatError",
    "ChatResult",
    "Decision",
    "EpisodeStats",
    "FixedPlanner",
    "LVLMPlanner",
    "MemoryEntry",
    "Planner",
    "PromptBuilder",
    "RecordingClient",
    "Reply",
    "ReplyError",
    "ReplayClient",
    "ReplayMissError",
    "ReplayPlanner",
    "StructuredOutput",
    "Templates",
    "encode_png",
    "make_planner",
    "parse_reply",
    "planner_kinds",
    "png_data_url",
    "register_planner",
    "request_key",
    "response_format",
]
