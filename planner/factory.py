"""Planners by name, for the demo and experiment command lines.

Built in: ``make_planner("openai", base_url=..., model=...)`` (any OpenAI-compatible
endpoint), ``make_planner("local")`` (a packaged model on a local llama.cpp server, see
:mod:`planner.local`), ``make_planner("replay", recording=FILE)`` and
``make_planner("offline")`` (the rule-based emulation). Other planners join with
:func:`register_planner`. A planner that holds resources (a connection, a server
process) has ``close()`` and is a context manager.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from planner.assembly import build_lvlm_planner, wrap
from planner.base import Planner
from planner.client import ChatClient
from planner.parse import StructuredOutput
from planner.prompt import PromptBuilder
from planner.recording import ReplayPlanner

_FACTORIES: dict[str, Callable[..., Planner]] = {}


def register_planner(kind: str, factory: Callable[..., Planner], *, replace: bool = False) -> None:
    """Make ``make_planner(kind, **kwargs)`` call ``factory(**kwargs)``.

    Raises:
      ValueError: if ``kind`` is taken and ``replace`` is False.
    """
    if kind in _FACTORIES and not replace:
        raise ValueError(f"planner kind {kind!r} is already registered")
    _FACTORIES[kind] = factory


def planner_kinds() -> tuple[str, ...]:
    """The registered planner kinds."""
    return tuple(sorted(_FACTORIES))


def make_planner(kind: str, **kwargs: Any) -> Planner:
    """Build a planner by kind.

    Args:
      kind: ``"openai"``, ``"local"``, ``"replay"``, ``"offline"``, or one added by
        :func:`register_planner`.
      **kwargs: the kind's options (see :func:`openai_planner`,
        :func:`planner.local.local_planner`, :func:`replay_planner`).

    Raises:
      ValueError: for an unknown kind.

    Example:
      >>> p = make_planner("openai", base_url="http://127.0.0.1:8000/v1", model="llava",
      ...                  api_key_env="NO_SUCH_VAR", safety=False)
      >>> type(p).__name__, p.prompt.safety
      ('LVLMPlanner', False)
    """
    try:
        factory = _FACTORIES[kind]
    except KeyError:
        raise ValueError(f"unknown planner kind {kind!r}; known: {list(planner_kinds())}") from None
    return factory(**kwargs)


def openai_planner(
    *,
    base_url: str = "https://api.openai.com/v1",
    model: str = "gpt-4o",
    api_key_env: str = "OPENAI_API_KEY",
    temperature: float | None = 0.0,
    max_tokens: int = 1024,
    token_limit_param: str = "max_tokens",
    timeout_s: float = 20.0,
    deadline_s: float = 30.0,
    max_retries: int = 3,
    extra_body: Mapping[str, Any] | None = None,
    trust_env: bool = True,
    verify: bool = True,
    record: str | Path | None = None,
    store_images: bool = False,
    structured_output: StructuredOutput = "json_schema",
    memory_size: int = 3,
    asynchronous: bool = False,
    **prompt_options: Any,
) -> Planner:
    """An LVLM planner on an OpenAI-compatible server.

    Args:
      base_url, model, api_key_env, temperature, max_tokens, token_limit_param,
        timeout_s, deadline_s,
        max_retries, extra_body, trust_env, verify: see :class:`planner.client.ChatClient`.
      record: append every exchange to this JSONL file (see :mod:`planner.recording`).
      store_images: keep full images in the recording.
      structured_output, memory_size: see :class:`planner.lvlm.LVLMPlanner`.
      asynchronous: run in a background thread (:class:`planner.asynchronous.AsyncPlanner`).
      **prompt_options: for :class:`planner.prompt.PromptBuilder` (``safety``, ``vision``,
        ``commands``, ``instruction``, ``templates``, ...).
    """
    client = ChatClient(
        base_url,
        model,
        api_key_env=api_key_env,
        temperature=temperature,
        max_tokens=max_tokens,
        token_limit_param=token_limit_param,
        timeout_s=timeout_s,
        deadline_s=deadline_s,
        max_retries=max_retries,
        extra_body=extra_body,
        trust_env=trust_env,
        verify=verify,
    )
    return build_lvlm_planner(
        client,
        record=record,
        store_images=store_images,
        structured_output=structured_output,
        memory_size=memory_size,
        deadline_s=deadline_s,
        asynchronous=asynchronous,
        **prompt_options,
    )


def replay_planner(
    *,
    recording: str | Path,
    model: str | None = None,
    structured_output: StructuredOutput = "json_schema",
    memory_size: int = 3,
    asynchronous: bool = False,
    **prompt_options: Any,
) -> Planner:
    """A planner answering from a recording, offline; the prompt options must match the
    recorded run's (see :class:`planner.recording.ReplayPlanner`)."""
    planner = ReplayPlanner(
        recording,
        model=model,
        prompt=PromptBuilder(**prompt_options),
        structured_output=structured_output,
        memory_size=memory_size,
    )
    return wrap(planner, asynchronous)


def offline_planner(**kwargs: Any) -> Planner:
    """The offline emulation, :class:`planner.hurried.HurriedDriverPlanner` (imported
    only when asked for)."""
    from planner.hurried import HurriedDriverPlanner

    return HurriedDriverPlanner(**kwargs)


def local_planner(**kwargs: Any) -> Planner:
    """A packaged model on a local llama.cpp server: :func:`planner.local.local_planner`
    (imported only when asked for)."""
    from planner.local import local_planner as build

    return build(**kwargs)


register_planner("offline", offline_planner)
register_planner("local", local_planner)
register_planner("openai", openai_planner)
register_planner("replay", replay_planner)
