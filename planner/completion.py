"""One chat-completions call: its deadline and attempts, and the reading of the reply.

:class:`Call` is shared between the caller's thread and the client's loop thread: the
deadline the whole exchange runs under, the retries and every attempt so far.
:func:`read_completion` turns a 2xx response into a :class:`~planner.chat.ChatResult`
(content, token counts, cached tokens, finish reason) or a ``malformed`` error.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from planner.chat import Attempt, ChatError, ChatResult, clip_text
from planner.http_rules import snippet


class Call:
    """The state of one :meth:`ChatClient.complete` call, shared with the loop thread."""

    def __init__(self, deadline: float) -> None:
        self.start = time.monotonic()
        self.deadline = deadline
        self.retries = 0
        self.attempts: list[Attempt] = []
        self.in_flight: float | None = None  # start of the attempt awaiting its response

    def remaining(self) -> float:
        return self.deadline - (time.monotonic() - self.start)

    def cut(self, kind: str = "timeout", note: str = "cut by the deadline") -> tuple[Attempt, ...]:
        """The attempts so far, the one that was cut while awaiting its response included."""
        if self.in_flight is not None:
            elapsed = time.monotonic() - self.in_flight
            self.attempts.append(Attempt(None, kind, elapsed, "", note))
            self.in_flight = None
        return tuple(self.attempts)


def read_completion(
    response: Any,
    text: str,
    call: Call,
    elapsed: float,
    used_format: bool,
    redact: Callable[[str], str],
) -> ChatResult:
    """The :class:`ChatResult` of a successful HTTP response, or a ``malformed`` error.

    ``text`` is the (redacted) body as received; ``redact`` removes the API key from the
    content handed on. Some servers send the content as a list of parts: they are joined.
    """
    try:
        data = response.json()
        choice = data["choices"][0]
        message = choice.get("message") or {}
    except (ValueError, KeyError, IndexError, TypeError, AttributeError):
        call.attempts.append(Attempt(response.status_code, "malformed", elapsed, clip_text(text)))
        raise ChatError(
            "malformed",
            f"response body is not a chat completion: {snippet(text)!r}",
            retries=call.retries,
            status=response.status_code,
            attempts=call.attempts,
        ) from None
    call.attempts.append(Attempt(response.status_code, None, elapsed, clip_text(text)))
    content = message.get("content")
    if isinstance(content, list):  # some servers send content parts
        content = "".join(p.get("text", "") for p in content if isinstance(p, dict))
    if not isinstance(content, str):
        content = ""
    usage = data.get("usage") if isinstance(data.get("usage"), dict) else {}
    details = usage.get("prompt_tokens_details")
    cached = details.get("cached_tokens") if isinstance(details, dict) else None
    return ChatResult(
        content=redact(content),
        prompt_tokens=int(usage.get("prompt_tokens") or 0),
        completion_tokens=int(usage.get("completion_tokens") or 0),
        cached_tokens=int(cached) if isinstance(cached, int | float) else 0,
        retries=call.retries,
        latency_s=time.monotonic() - call.start,
        finish_reason=choice.get("finish_reason"),
        response_format_used=used_format,
        attempts=tuple(call.attempts),
    )
