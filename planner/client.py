"""An OpenAI-compatible chat-completions client over httpx (OpenAI, vLLM, Ollama, llama.cpp).

``POST {base_url}/chat/completions`` with retries (exponential backoff with jitter on 429,
5xx and connection errors, honouring ``Retry-After``) inside a hard per-decision deadline:
the whole exchange, retries and waits included, runs under :func:`asyncio.timeout`, which
cancels a stalled read instead of waiting for a socket timeout to fire.

The API key is read from an environment variable whose *name* is configurable. It goes
into the ``Authorization`` header and nowhere else: it is not in ``repr``, logs, errors
(server text that echoes it is redacted) or recordings.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import dataclasses
import email.utils
import importlib.util
import logging
import os
import random
import ssl
import time
from collections.abc import Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

log = logging.getLogger(__name__)

Messages = Sequence[Mapping[str, Any]]


class ChatError(Exception):
    """A chat request that produced no answer.

    Attributes:
      kind: ``"timeout"`` (the deadline passed), ``"http"`` (an error status, after
        retries where retryable), ``"connection"`` (after retries) or ``"malformed"``
        (the response body is not a chat completion).
      retries: retries spent before giving up.
      status: the last HTTP status, if any.
    """

    def __init__(self, kind: str, message: str, *, retries: int = 0, status: int | None = None):
        super().__init__(message)
        self.kind = kind
        self.retries = retries
        self.status = status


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
      retries: retries spent (0 when the first attempt answered).
      latency_s: wall-clock time of the exchange, retries included [s].
      finish_reason: the choice's ``finish_reason``, if given.
      response_format_used: whether the answering request carried ``response_format``.
      replayed: True when served from a recording.
    """

    content: str
    prompt_tokens: int = 0
    completion_tokens: int = 0
    retries: int = 0
    latency_s: float = 0.0
    finish_reason: str | None = None
    response_format_used: bool = False
    replayed: bool = False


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


class _Secret:
    """Holds the API key; prints as a placeholder."""

    __slots__ = ("_value",)

    def __init__(self, value: str) -> None:
        self._value = value

    def reveal(self) -> str:
        return self._value

    def __repr__(self) -> str:
        return "<secret>" if self._value else "<none>"


def _retry_after(value: str | None) -> float | None:
    """Seconds to wait from a ``Retry-After`` header (seconds or an HTTP date)."""
    if not value:
        return None
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    return max(0.0, when.timestamp() - time.time())


def _run_on_new_loop(coro: Any) -> Any:
    # Not asyncio.run: at exit it waits for the default executor, where a hung DNS lookup
    # would outlive the deadline; loop.close() lets that thread go.
    loop = asyncio.new_event_loop()
    try:
        return loop.run_until_complete(coro)
    finally:
        try:
            loop.run_until_complete(loop.shutdown_asyncgens())
        finally:
            loop.close()


def _run(coro: Any) -> Any:
    """Run a coroutine to completion from synchronous code, even inside a running loop
    (a notebook): then it runs on a fresh loop in a helper thread."""
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        return _run_on_new_loop(coro)
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        return pool.submit(_run_on_new_loop, coro).result()


def _snippet(text: str, limit: int = 200) -> str:
    """A server's error text on one line, for messages and logs."""
    return " ".join(text.split())[:limit]


class ChatClient:
    """Chat completions against any OpenAI-compatible server.

    Args:
      base_url: the API root, e.g. ``"https://api.openai.com/v1"`` or
        ``"http://localhost:11434/v1"``; ``/chat/completions`` is appended.
      model: the model name sent with each request.
      api_key_env: name of the environment variable holding the API key; when it is
        unset or empty no ``Authorization`` header is sent (local servers).
      temperature: sampling temperature.
      max_tokens: completion token limit.
      timeout_s: limit for one HTTP attempt [s].
      deadline_s: default limit for a whole :meth:`complete` call, retries included [s].
      max_retries: retries after the first attempt on 429, 5xx and connection errors.
      backoff_s: first backoff delay; it doubles per retry, with jitter [s].
      backoff_max_s: cap on one backoff delay [s].
      extra_body: more request fields (``seed``, ``top_p``, ...), part of :attr:`params`.
      extra_headers: more HTTP headers (never logged).
      trust_env: let httpx read proxy and CA settings from the environment.
      verify: TLS verification: True, False (a self-signed local server) or a context.
      rng: randomness for the jitter.

    Example:
      >>> client = ChatClient("http://127.0.0.1:8000/v1", "llava", api_key_env="NO_SUCH_VAR")
      >>> client.params["model"], client.url
      ('llava', 'http://127.0.0.1:8000/v1/chat/completions')
    """

    def __init__(
        self,
        base_url: str,
        model: str,
        *,
        api_key_env: str = "OPENAI_API_KEY",
        temperature: float = 0.0,
        max_tokens: int = 1024,
        timeout_s: float = 20.0,
        deadline_s: float = 30.0,
        max_retries: int = 3,
        backoff_s: float = 0.5,
        backoff_max_s: float = 8.0,
        extra_body: Mapping[str, Any] | None = None,
        extra_headers: Mapping[str, str] | None = None,
        trust_env: bool = True,
        verify: bool | ssl.SSLContext = True,
        rng: random.Random | None = None,
    ) -> None:
        if importlib.util.find_spec("httpx") is None:  # pragma: no cover - install-dependent
            raise ImportError("the LVLM client needs httpx: pip install 'mpcbuilder[llm]'")
        self.url = base_url.rstrip("/") + "/chat/completions"
        self.model = model
        self.api_key_env = api_key_env
        self._key = _Secret(os.environ.get(api_key_env, ""))
        self.temperature = float(temperature)
        self.max_tokens = int(max_tokens)
        self.timeout_s = float(timeout_s)
        self.deadline_s = float(deadline_s)
        self.max_retries = int(max_retries)
        self.backoff_s = float(backoff_s)
        self.backoff_max_s = float(backoff_max_s)
        self.extra_body = dict(extra_body or {})
        self._extra_headers = dict(extra_headers or {})
        self.trust_env = trust_env
        self._verify = verify
        self._ssl: ssl.SSLContext | None = None
        self._rng = rng or random.Random()
        #: Set to False once the server rejects ``response_format``; later requests omit it.
        self.response_format_supported = True

    def __repr__(self) -> str:
        return f"ChatClient(url={self.url!r}, model={self.model!r}, api_key={self._key!r})"

    @property
    def params(self) -> dict[str, Any]:
        """Model and sampling parameters sent with every request."""
        return {
            "model": self.model,
            "temperature": self.temperature,
            "max_tokens": self.max_tokens,
            **self.extra_body,
        }

    def redact(self, text: str) -> str:
        """``text`` with the API key, should it occur, replaced by ``***``."""
        key = self._key.reveal()
        return text.replace(key, "***") if key else text

    def _headers(self) -> dict[str, str]:
        headers = {"Accept": "application/json", **self._extra_headers}
        if self._key.reveal():
            headers["Authorization"] = f"Bearer {self._key.reveal()}"
        return headers

    def backoff(self, retry: int) -> float:
        """Delay before retry number ``retry`` (0-based): exponential, equal jitter."""
        delay = min(self.backoff_max_s, self.backoff_s * 2**retry)
        return delay / 2 + self._rng.uniform(0, delay / 2)

    def complete(
        self,
        messages: Messages,
        *,
        response_format: Mapping[str, Any] | None = None,
        deadline_s: float | None = None,
    ) -> ChatResult:
        """Send one chat request; retry transient failures until the deadline.

        Args:
          messages: chat-completions ``messages``.
          response_format: the ``response_format`` field; dropped (for this and later
            requests) if the server rejects it with 400/422.
          deadline_s: limit for the whole call, retries included; default
            :attr:`deadline_s`.

        Returns:
          The :class:`ChatResult`.

        Raises:
          ChatError: on timeout, a non-retryable status, or when retries run out.
        """
        deadline = self.deadline_s if deadline_s is None else float(deadline_s)
        state = {"retries": 0}
        start = time.monotonic()

        async def bounded() -> ChatResult:
            try:
                async with asyncio.timeout(deadline):
                    return await self._exchange(messages, response_format, state, start, deadline)
            except TimeoutError:
                raise ChatError(
                    "timeout",
                    f"no answer within the {deadline:g} s deadline",
                    retries=state["retries"],
                ) from None

        return _run(bounded())

    async def _exchange(
        self,
        messages: Messages,
        response_format: Mapping[str, Any] | None,
        state: dict[str, int],
        start: float,
        deadline: float,
    ) -> ChatResult:
        import httpx

        body: dict[str, Any] = {"messages": list(messages), **self.params}
        send_format = response_format is not None and self.response_format_supported
        dropped_format = False
        if self._ssl is None:  # built once: it costs more than the rest of a local request
            self._ssl = httpx.create_ssl_context(verify=self._verify, trust_env=self.trust_env)
        async with httpx.AsyncClient(
            headers=self._headers(), verify=self._ssl, trust_env=self.trust_env
        ) as http:
            while True:
                payload = dict(body, response_format=response_format) if send_format else body
                remaining = deadline - (time.monotonic() - start)
                timeout = httpx.Timeout(max(1e-3, min(self.timeout_s, remaining)))
                wait, status = None, None
                try:
                    response = await http.post(self.url, json=payload, timeout=timeout)
                except httpx.TimeoutException as err:
                    kind, problem = "timeout", f"attempt timed out ({type(err).__name__})"
                except httpx.TransportError as err:
                    kind, problem = "connection", f"{type(err).__name__}: {err}"
                else:
                    status = response.status_code
                    if status < 400:
                        if dropped_format:
                            self.response_format_supported = False
                            log.warning(
                                "%s does not take response_format; prompt-only JSON from now on",
                                self.url,
                            )
                        return self._result(response, state["retries"], start, send_format)
                    detail = _snippet(self.redact(response.text))
                    if send_format and status in (400, 422):
                        # Servers without structured output reject the field: resend at
                        # once without it (not a retry), and keep it off if that works.
                        log.info("HTTP %d with response_format; resending without it", status)
                        send_format, dropped_format = False, True
                        continue
                    if status != 429 and status < 500:
                        raise ChatError(
                            "http",
                            f"HTTP {status}: {detail}",
                            retries=state["retries"],
                            status=status,
                        )
                    kind, problem = "http", f"HTTP {status}: {detail}"
                    wait = _retry_after(response.headers.get("retry-after"))
                problem = self.redact(problem)
                retries = state["retries"]
                if retries >= self.max_retries:
                    raise ChatError(
                        kind, f"{problem} (after {retries} retries)", retries=retries, status=status
                    )
                delay = self.backoff(retries) if wait is None else max(wait, self.backoff(retries))
                if delay >= deadline - (time.monotonic() - start):
                    raise ChatError(
                        "timeout",
                        f"{problem}; the next try in {delay:.2f} s would pass the "
                        f"{deadline:g} s deadline",
                        retries=retries,
                        status=status,
                    )
                log.info(
                    "chat request failed (%s); retry %d in %.2f s", problem, retries + 1, delay
                )
                await asyncio.sleep(delay)
                state["retries"] += 1

    def _result(self, response: Any, retries: int, start: float, used_format: bool) -> ChatResult:
        try:
            data = response.json()
            choice = data["choices"][0]
            message = choice.get("message") or {}
        except (ValueError, KeyError, IndexError, TypeError, AttributeError):
            raise ChatError(
                "malformed",
                f"response body is not a chat completion: {_snippet(self.redact(response.text))!r}",
                retries=retries,
                status=response.status_code,
            ) from None
        content = message.get("content")
        if isinstance(content, list):  # some servers send content parts
            content = "".join(p.get("text", "") for p in content if isinstance(p, dict))
        if not isinstance(content, str):
            content = ""
        usage = data.get("usage") if isinstance(data.get("usage"), dict) else {}
        return ChatResult(
            content=self.redact(content),
            prompt_tokens=int(usage.get("prompt_tokens") or 0),
            completion_tokens=int(usage.get("completion_tokens") or 0),
            retries=retries,
            latency_s=time.monotonic() - start,
            finish_reason=choice.get("finish_reason"),
            response_format_used=used_format,
        )
