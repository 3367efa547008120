"""What a chat backend takes and gives: messages in; a result, or an error, out.

The types every backend shares (the HTTP client, the recorder, the replayer, the local
model's backend), apart from any transport: :class:`ChatResult`, :class:`ChatError`
with its :class:`Attempt` records, :class:`ReplayMissError` and the
:class:`ChatBackend` protocol.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

Messages = Sequence[Mapping[str, Any]]

#: What an :class:`Attempt` keeps of a server's reply [characters].
ATTEMPT_TEXT_CHARS = 4000


@dataclasses.dataclass(frozen=True)
class Attempt:
    """One HTTP attempt of a chat request, kept for the recording.

    Attributes:
      status: the HTTP status, None when no response came (timeout, connection error).
      error: None for the attempt that answered; else its fault: ``"http"``,
        ``"timeout"``, ``"connection"``, ``"malformed"``, ``"unsupported"``, or
        ``"rejected"`` (the server refused a request field and the request was resent
        adapted, see ``note``).
      elapsed_s: wall-clock time of the attempt [s].
      text: what came back (the body, or the transport error), the API key redacted, cut
        to :data:`ATTEMPT_TEXT_CHARS`.
      note: what the client did about it, if anything special.
    """

    status: int | None
    error: str | None
    elapsed_s: float
    text: str = ""
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dict (for recordings)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Attempt:
        """Inverse of :meth:`to_dict`; unknown keys are ignored."""
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


def clip_text(text: str, limit: int = ATTEMPT_TEXT_CHARS) -> str:
    return text if len(text) <= limit else f"{text[:limit]}… ({len(text)} characters)"


class ChatError(Exception):
    """A chat request that produced no answer.

    Attributes:
      kind: ``"timeout"`` (the deadline passed), ``"http"`` (an error status, after
        retries where retryable), ``"unsupported"`` (the server says it cannot serve
        this request, e.g. an image to a text-only model; never retried),
        ``"connection"`` (after retries) or ``"malformed"`` (the response body is not a
        chat completion).
      retries: retries spent before giving up.
      status: the last HTTP status, if any.
      attempts: the HTTP attempts made, oldest first (see :class:`Attempt`).
    """

    def __init__(
        self,
        kind: str,
        message: str,
        *,
        retries: int = 0,
        status: int | None = None,
        attempts: Sequence[Attempt] = (),
    ):
        super().__init__(message)
        self.kind = kind
        self.retries = retries
        self.status = status
        self.attempts = tuple(attempts)


class ReplayMissError(LookupError):
    """A replayed request is not in the recording. Not a fault to drive through: the
    replay no longer matches the recorded run, so planners let it propagate.

    Attributes:
      key: the request's key (see :func:`planner.recording.request_key`).
    """

    def __init__(self, key: str, message: str) -> None:
        super().__init__(message)
        self.key = key


@dataclasses.dataclass(frozen=True)
class ChatResult:
    """One answered chat request.

    Attributes:
      content: the assistant message's text ("" when the server sent none).
      prompt_tokens: from the response's ``usage`` (0 if absent).
      completion_tokens: from the response's ``usage`` (0 if absent).
      cached_tokens: prompt tokens the server's prompt cache served
        (``usage.prompt_tokens_details.cached_tokens``, as OpenAI, vLLM and llama.cpp
        report it; 0 if absent).
      retries: retries spent (0 when the first attempt answered).
      latency_s: wall-clock time of the exchange, retries included [s].
      finish_reason: the choice's ``finish_reason``, if given (``"length"``: cut off by
        the token limit).
      response_format_used: whether the answering request carried ``response_format``.
      replayed: True when served from a recording.
      attempts: the HTTP attempts, oldest first, the answering one last (see
        :class:`Attempt`); empty when replaying a recording that has none.
    """

    content: str
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cached_tokens: int = 0
    retries: int = 0
    latency_s: float = 0.0
    finish_reason: str | None = None
    response_format_used: bool = False
    replayed: bool = False
    attempts: tuple[Attempt, ...] = dataclasses.field(default=(), repr=False)


@runtime_checkable
class ChatBackend(Protocol):
    """Anything that answers chat requests: the HTTP client, a recorder, a replayer."""

    @property
    def params(self) -> dict[str, Any]:
        """Model and sampling parameters: with the messages, they define a request."""

    def complete(
        self,
        messages: Messages,
        *,
        response_format: Mapping[str, Any] | None = None,
        deadline_s: float | None = None,
    ) -> ChatResult:
        """Answer one request, or raise :class:`ChatError`."""
