"""An OpenAI-compatible chat-completions client over httpx (OpenAI, vLLM, Ollama, llama.cpp).

``POST {base_url}/chat/completions`` with retries (exponential backoff with jitter on 408,
409, 429, 5xx and connection errors, honouring ``Retry-After``) inside a hard per-decision
deadline: the whole exchange, retries and waits included, runs under :func:`asyncio.timeout`,
which cancels a stalled read instead of waiting for a socket timeout to fire.

Each :class:`ChatClient` keeps one ``httpx.AsyncClient`` on a private event loop in a daemon
thread, so consecutive decisions reuse one kept-alive connection (no TCP and TLS handshake
per decision), from synchronous code, from inside a running loop (a notebook) and from
several threads alike. :meth:`ChatClient.close` releases them.

The client adapts to what a server rejects, once, and keeps the change: ``response_format``
(dropped), ``max_tokens`` versus ``max_completion_tokens`` and a non-default ``temperature``
(OpenAI's reasoning models). A request the server says it does not support (a text-only
model sent an image) is not retried: it fails at once with kind ``"unsupported"``.

The API key is read from an environment variable whose *name* is configurable. It goes
into the ``Authorization`` header and nowhere else: it is not in ``repr``, logs, errors
(server text that echoes it is redacted) or recordings.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import importlib.util
import logging
import os
import random
import ssl
import threading
import time
import weakref
from collections.abc import Mapping
from typing import Any

from planner.adaptation import TOKEN_PARAMS, TokenLimitParam, adapt_request
from planner.chat import (  # noqa: F401 (re-exported: the client's errors and results)
    ATTEMPT_TEXT_CHARS,
    Attempt,
    ChatBackend,
    ChatError,
    ChatResult,
    Messages,
    ReplayMissError,
    clip_text,
)
from planner.completion import Call, read_completion
from planner.http_rules import (
    UNSUPPORTED,
    error_fields,
    retry_after,
    should_retry,
    snippet,
)
from planner.transport import Transport

log = logging.getLogger(__name__)

# Longer than httpx's 5 s default: decisions come seconds apart, and a server that closed
# the connection meanwhile is detected before reuse (httpcore checks the socket).
_KEEPALIVE_S = 30.0
# complete() waits this long past the deadline for the loop thread before giving up on it.
_GRACE_S = 5.0


class _Secret:
    """Holds the API key; prints as a placeholder."""

    __slots__ = ("_value",)

    def __init__(self, value: str) -> None:
        self._value = value

    def reveal(self) -> str:
        return self._value

    def __repr__(self) -> str:
        return "<secret>" if self._value else "<none>"


class ChatClient:
    """Chat completions against any OpenAI-compatible server.

    One kept-alive connection serves consecutive requests; :meth:`close` (or a ``with``
    block) releases it and the client's loop thread, and a later request opens them
    again. A client that is garbage-collected is closed too.

    Args:
      base_url: the API root, e.g. ``"https://api.openai.com/v1"`` or
        ``"http://localhost:11434/v1"``; ``/chat/completions`` is appended.
      model: the model name sent with each request.
      api_key_env: name of the environment variable holding the API key; when it is
        unset or empty no ``Authorization`` header is sent (local servers).
      temperature: sampling temperature; None sends none (the server's default). A
        server that accepts only its default (OpenAI's reasoning models) gets none from
        then on.
      max_tokens: completion token limit.
      token_limit_param: the field that carries ``max_tokens``: ``"max_tokens"`` or
        ``"max_completion_tokens"`` (OpenAI's reasoning models); switched once when the
        server asks for the other.
      timeout_s: limit for one HTTP attempt [s].
      deadline_s: default limit for a whole :meth:`complete` call, retries included [s].
      max_retries: retries after the first attempt on 408, 409, 429, 5xx and connection
        errors.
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
      >>> ChatClient("http://h/v1", "o3", api_key_env="NO_SUCH_VAR", temperature=None,
      ...            token_limit_param="max_completion_tokens").params
      {'model': 'o3', 'max_completion_tokens': 1024}
    """

    def __init__(
        self,
        base_url: str,
        model: str,
        *,
        api_key_env: str = "OPENAI_API_KEY",
        temperature: float | None = 0.0,
        max_tokens: int = 1024,
        token_limit_param: TokenLimitParam = "max_tokens",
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
        if token_limit_param not in TOKEN_PARAMS:
            raise ValueError(f"token_limit_param must be one of {TOKEN_PARAMS}")
        self.url = base_url.rstrip("/") + "/chat/completions"
        self.model = model
        self.api_key_env = api_key_env
        self._key = _Secret(os.environ.get(api_key_env, ""))
        self.temperature = None if temperature is None else float(temperature)
        self.max_tokens = int(max_tokens)
        self.token_limit_param: TokenLimitParam = token_limit_param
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
        self._lock = threading.Lock()
        self._transport: Transport | None = None
        self._finalizer: weakref.finalize | None = None
        self._warned: set[str] = set()

    def __repr__(self) -> str:
        return f"ChatClient(url={self.url!r}, model={self.model!r}, api_key={self._key!r})"

    def __enter__(self) -> ChatClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def params(self) -> dict[str, Any]:
        """Model and sampling parameters, as the next request sends them."""
        params: dict[str, Any] = {"model": self.model}
        if self.temperature is not None:
            params["temperature"] = self.temperature
        params[self.token_limit_param] = self.max_tokens
        return {**params, **self.extra_body}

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

    def close(self) -> None:
        """Close the connection and stop the client's loop thread; idempotent. A request
        in flight on another thread fails with a ``"connection"`` :class:`ChatError`."""
        with self._lock:
            finalizer, self._finalizer, self._transport = self._finalizer, None, None
        if finalizer is not None:
            finalizer()

    def _open(self) -> Transport:
        """The transport, started on first use (call with the lock held)."""
        if self._transport is None:
            import httpx

            if self._ssl is None:  # built once: it costs more than the rest of a local request
                self._ssl = httpx.create_ssl_context(verify=self._verify, trust_env=self.trust_env)
            http = httpx.AsyncClient(
                headers=self._headers(),
                verify=self._ssl,
                trust_env=self.trust_env,
                limits=httpx.Limits(keepalive_expiry=_KEEPALIVE_S),
            )
            self._transport = Transport(http)
            # Holds the transport, not the client, so that the client can be collected.
            self._finalizer = weakref.finalize(self, self._transport.close)
        return self._transport

    def complete(
        self,
        messages: Messages,
        *,
        response_format: Mapping[str, Any] | None = None,
        deadline_s: float | None = None,
    ) -> ChatResult:
        """Send one chat request; retry transient failures until the deadline.

        Safe to call from several threads at once, and from inside a running event loop
        (it blocks that loop's thread until the answer, as any synchronous call does).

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
        call = Call(self.deadline_s if deadline_s is None else float(deadline_s))
        with self._lock:  # so that close() cannot stop the loop between open and submit
            transport = self._open()
            if threading.current_thread() is transport.thread:
                raise RuntimeError("ChatClient.complete() called on the client's own loop")
            future = transport.submit(
                self._bounded(messages, response_format, call, transport.http)
            )
        try:
            return future.result(timeout=max(0.0, call.remaining()) + _GRACE_S)
        except concurrent.futures.TimeoutError:  # the loop thread is stuck: give up on it
            future.cancel()
            raise ChatError(
                "timeout",
                f"no answer within the {call.deadline:g} s deadline (the client's loop is stuck)",
                retries=call.retries,
                attempts=tuple(call.attempts),
            ) from None
        except concurrent.futures.CancelledError:  # close() cancelled it; the loop is done
            raise ChatError(
                "connection",
                "the client was closed during the request",
                retries=call.retries,
                attempts=call.cut("connection", "cut by close()"),
            ) from None
        except BaseException:  # KeyboardInterrupt: do not leave the request running
            future.cancel()
            raise

    async def _bounded(
        self,
        messages: Messages,
        response_format: Mapping[str, Any] | None,
        call: Call,
        http: Any,
    ) -> ChatResult:
        try:
            async with asyncio.timeout(max(0.0, call.remaining())):
                return await self._exchange(messages, response_format, call, http)
        except TimeoutError:
            raise ChatError(
                "timeout",
                f"no answer within the {call.deadline:g} s deadline",
                retries=call.retries,
                attempts=call.cut(),
            ) from None

    def _warn_once(self, what: str, message: str, *args: Any) -> None:
        if what not in self._warned:
            self._warned.add(what)
            log.warning(message, *args)

    async def _exchange(
        self,
        messages: Messages,
        response_format: Mapping[str, Any] | None,
        call: Call,
        http: Any,
    ) -> ChatResult:
        import httpx

        adapted: set[str] = set()
        while True:
            send_format = (
                response_format is not None
                and self.response_format_supported
                and "response_format" not in adapted
            )
            # Built per attempt: an adaptation changes the parameters.
            payload: dict[str, Any] = {"messages": list(messages), **self.params}
            if send_format:
                payload["response_format"] = response_format
            timeout = httpx.Timeout(max(1e-3, min(self.timeout_s, call.remaining())))
            wait, status = None, None
            began = call.in_flight = time.monotonic()
            try:
                response = await http.post(self.url, json=payload, timeout=timeout)
            except httpx.TimeoutException as err:
                kind, problem = "timeout", f"attempt timed out ({type(err).__name__})"
                seen = type(err).__name__
            except httpx.TransportError as err:
                kind = "connection"
                problem = seen = self.redact(f"{type(err).__name__}: {err}")
            else:
                status = response.status_code
                seen = self.redact(response.text)
            call.in_flight = None
            elapsed = time.monotonic() - began
            if status is not None:
                if status < 400:
                    result = read_completion(
                        response, seen, call, elapsed, send_format, self.redact
                    )
                    if response_format is not None and "response_format" in adapted:
                        self.response_format_supported = False
                        log.warning(
                            "%s does not take response_format; prompt-only JSON from now on",
                            self.url,
                        )
                    return result
                note = adapt_request(self, status, seen, send_format, adapted)
                if note is not None:
                    call.attempts.append(
                        Attempt(status, "rejected", elapsed, clip_text(seen), note)
                    )
                    continue
                detail = snippet(seen)
                message = error_fields(seen)[0]
                if status not in (408, 429) and UNSUPPORTED.search(message):
                    call.attempts.append(Attempt(status, "unsupported", elapsed, clip_text(seen)))
                    raise ChatError(
                        "unsupported",
                        f"HTTP {status}: {detail}",
                        retries=call.retries,
                        status=status,
                        attempts=call.attempts,
                    )
                call.attempts.append(Attempt(status, "http", elapsed, clip_text(seen)))
                if not should_retry(status, response.headers):
                    raise ChatError(
                        "http",
                        f"HTTP {status}: {detail}",
                        retries=call.retries,
                        status=status,
                        attempts=call.attempts,
                    )
                kind, problem = "http", f"HTTP {status}: {detail}"
                wait = retry_after(response.headers)
            else:
                call.attempts.append(Attempt(None, kind, elapsed, clip_text(seen)))
            retries = call.retries
            if retries >= self.max_retries:
                raise ChatError(
                    kind,
                    f"{problem} (after {retries} retries)",
                    retries=retries,
                    status=status,
                    attempts=call.attempts,
                )
            delay = self.backoff(retries) if wait is None else max(wait, self.backoff(retries))
            if delay >= call.remaining():
                raise ChatError(
                    "timeout",
                    f"{problem}; the next try in {delay:.2f} s would pass the "
                    f"{call.deadline:g} s deadline",
                    retries=retries,
                    status=status,
                    attempts=call.attempts,
                )
            log.info("chat request failed (%s); retry %d in %.2f s", problem, retries + 1, delay)
            await asyncio.sleep(delay)
            call.retries += 1
