"""An LVLM planner put together from a chat backend: recording and background thread
included (the part every LLM planner kind shares, :mod:`planner.factory`'s and
:mod:`planner.local`'s)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from planner.asynchronous import AsyncPlanner
from planner.base import Planner
from planner.client import ChatBackend
from planner.lvlm import LVLMPlanner
from planner.parse import StructuredOutput
from planner.prompt import PromptBuilder
from planner.recording import RecordingClient


def wrap(planner: LVLMPlanner, asynchronous: bool) -> Planner:
    """``planner``, in a background thread when ``asynchronous``."""
    return AsyncPlanner(planner) if asynchronous else planner


def build_lvlm_planner(
    backend: ChatBackend,
    *,
    record: str | Path | None = None,
    store_images: bool = False,
    structured_output: StructuredOutput = "json_schema",
    memory_size: int = 3,
    deadline_s: float | None = None,
    asynchronous: bool = False,
    **prompt_options: Any,
) -> Planner:
    """An :class:`planner.lvlm.LVLMPlanner` on ``backend``, recorded to ``record`` when
    given, in a background thread when ``asynchronous`` (the part every LVLM kind
    shares)."""
    if record is not None:
        backend = RecordingClient(backend, record, store_images=store_images)
    planner = LVLMPlanner(
        backend,
        prompt=PromptBuilder(**prompt_options),
        structured_output=structured_output,
        memory_size=memory_size,
        deadline_s=deadline_s,
    )
    return wrap(planner, asynchronous)
