"""A real, scriptable OpenAI chat-completions server on 127.0.0.1, for tests.

Standard library only, so any test (the planner's, the closed-loop highway test) can use
it, directly or through the ``chat_server`` fixture of ``tests/planner/conftest.py``::

    with ChatServer() as server:
        server.script(answer("IDLE"), status(429, retry_after="1"), answer("LANE_LEFT"))
        client = ChatClient(server.base_url, "test-model", ...)

Each request to ``POST .../chat/completions`` takes the next action of the script; when
the script is used up, ``server.default`` answers. Every request is kept in
``server.requests`` (path, headers, parsed JSON body, the client's port), and
``server.connections`` counts the TCP connections accepted (keep-alive reuse shows there).
"""

from __future__ import annotations

import dataclasses
import http.server
import json
import threading
from collections import deque
from collections.abc import Callable
from typing import Any

Action = Callable[["_Handler", dict[str, Any]], None]


@dataclasses.dataclass
class Request:
    """One request as the server saw it."""

    path: str
    headers: dict[str, str]
    body: Any
    port: int = 0  # the client's side of the connection: equal ports, one connection


def completion(
    content: str | None, *, usage: tuple[int, int] = (120, 30), finish_reason: str = "stop"
) -> dict[str, Any]:
    """A chat-completions response body carrying ``content``."""
    return {
        "id": "chatcmpl-test",
        "object": "chat.completion",
        "model": "test-model",
        "choices": [
            {
                "index": 0,
                "message": {"role": "assistant", "content": content},
                "finish_reason": finish_reason,
            }
        ],
        "usage": {
            "prompt_tokens": usage[0],
            "completion_tokens": usage[1],
            "total_tokens": sum(usage),
        },
    }


def _send(handler: _Handler, code: int, body: bytes, headers: dict[str, str] | None = None):
    handler.send_response(code)
    handler.send_header("Content-Type", "application/json")
    handler.send_header("Content-Length", str(len(body)))
    for name, value in (headers or {}).items():
        handler.send_header(name, value)
    handler.end_headers()
    handler.wfile.write(body)


# -- actions ---------------------------------------------------------------------------


def text(
    content: str | None, *, usage: tuple[int, int] = (120, 30), finish_reason: str = "stop"
) -> Action:
    """Answer 200 with this assistant content (prose, broken JSON, anything);
    ``finish_reason="length"`` for a reply cut off by the token limit."""

    def act(handler: _Handler, body: dict[str, Any]) -> None:
        reply = completion(content, usage=usage, finish_reason=finish_reason)
        _send(handler, 200, json.dumps(reply).encode())

    return act


def respond(make_content: Callable[[dict[str, Any]], str | None]) -> Action:
    """Answer 200 with ``make_content(request_body)``: a scripted model that reads its
    prompt (e.g. ``server.default = respond(...)`` for a closed-loop test)."""

    def act(handler: _Handler, body: dict[str, Any]) -> None:
        text(make_content(body))(handler, body)

    return act


def answer(command: str, reasoning: str = "The lane is clear.", **kw: Any) -> Action:
    """Answer 200 with well-formed ``{"reasoning", "command"}`` JSON."""
    return text(json.dumps({"reasoning": reasoning, "command": command}), **kw)


def status(
    code: int,
    *,
    retry_after: str | None = None,
    message: str = "error",
    headers: dict[str, str] | None = None,
) -> Action:
    """Answer with an HTTP error status (and ``Retry-After`` and other headers if
    given)."""
    return error(code, {"message": message, "code": code}, retry_after=retry_after, headers=headers)


def error(
    code: int,
    fields: dict[str, Any],
    *,
    retry_after: str | None = None,
    headers: dict[str, str] | None = None,
) -> Action:
    """Answer with an HTTP error status and the body ``{"error": fields}``."""

    def act(handler: _Handler, body: dict[str, Any]) -> None:
        sent = dict(headers or {})
        if retry_after is not None:
            sent["Retry-After"] = retry_after
        _send(handler, code, json.dumps({"error": fields}).encode(), sent)

    return act


def has_image(body: dict[str, Any]) -> bool:
    """Whether a request body carries an ``image_url`` content part."""
    return any(
        isinstance(part, dict) and part.get("type") == "image_url"
        for message in body.get("messages") or ()
        if isinstance(message.get("content"), list)
        for part in message["content"]
    )


#: llama.cpp's answer to an image when it runs without a multimodal projector.
NO_MMPROJ = {
    "code": 500,
    "message": "image input is not supported - hint: if this is unexpected, you may need to "
    "provide the mmproj",
    "type": "server_error",
}
#: OpenAI's answers to a reasoning model sent ``max_tokens`` or a non-default temperature.
NO_MAX_TOKENS = {
    "message": "Unsupported parameter: 'max_tokens' is not supported with this model. "
    "Use 'max_completion_tokens' instead.",
    "type": "invalid_request_error",
    "param": "max_tokens",
    "code": "unsupported_parameter",
}
NO_TEMPERATURE = {
    "message": "Unsupported value: 'temperature' does not support 0.0 with this model. "
    "Only the default (1) value is supported.",
    "type": "invalid_request_error",
    "param": "temperature",
    "code": "unsupported_value",
}


def text_only_model(then: Action) -> Action:
    """llama.cpp without an mmproj: HTTP 500 :data:`NO_MMPROJ` to a request carrying an
    image, else run ``then``."""

    def act(handler: _Handler, body: dict[str, Any]) -> None:
        (error(500, NO_MMPROJ) if has_image(body) else then)(handler, body)

    return act


def reasoning_model(then: Action) -> Action:
    """An OpenAI reasoning model: HTTP 400 to ``max_tokens`` (:data:`NO_MAX_TOKENS`) and
    to a temperature other than 1 (:data:`NO_TEMPERATURE`), else run ``then``."""

    def act(handler: _Handler, body: dict[str, Any]) -> None:
        if "max_tokens" in body:
            error(400, NO_MAX_TOKENS)(handler, body)
        elif body.get("temperature", 1) != 1:
            error(400, NO_TEMPERATURE)(handler, body)
        else:
            then(handler, body)

    return act


def stall(seconds: float, then: Action | None = None) -> Action:
    """Wait (interruptibly, until the server stops), then run ``then`` if the client is
    still there."""

    def act(handler: _Handler, body: dict[str, Any]) -> None:
        if handler.server.stopping.wait(seconds):
            return
        (then or answer("IDLE"))(handler, body)

    return act


def close() -> Action:
    """Close the connection without sending a response."""

    def act(handler: _Handler, body: dict[str, Any]) -> None:
        handler.close_connection = True

    return act


def invalid_body() -> Action:
    """Answer 200 with a body that is not JSON."""

    def act(handler: _Handler, body: dict[str, Any]) -> None:
        _send(handler, 200, b'{"choices": [{"message": oops')

    return act


def reject_response_format(then: Action) -> Action:
    """Answer 400 to a request carrying ``response_format`` (like a server without
    structured output), else run ``then``."""

    def act(handler: _Handler, body: dict[str, Any]) -> None:
        if "response_format" in body:
            status(400, message="response_format is not supported")(handler, body)
        else:
            then(handler, body)

    return act


# -- the server ------------------------------------------------------------------------


class _Handler(http.server.BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"
    # The headers and the body go out in two writes: on a kept-alive connection Nagle's
    # algorithm would hold the body for the client's delayed ACK (40 ms a request).
    disable_nagle_algorithm = True
    server: _Server

    def log_message(self, format: str, *args: Any) -> None:  # keep test output clean
        pass

    def setup(self) -> None:
        super().setup()
        self.server.owner._connected()

    def do_POST(self) -> None:
        length = int(self.headers.get("Content-Length", 0))
        raw = self.rfile.read(length)
        try:
            body = json.loads(raw)
        except json.JSONDecodeError:
            body = None
        port = self.client_address[1]
        self.server.owner._record(Request(self.path, dict(self.headers.items()), body, port))
        if not self.path.rstrip("/").endswith("/chat/completions"):
            status(404, message=f"no route {self.path}")(self, body or {})
            return
        action = self.server.owner._next()
        try:
            action(self, body if isinstance(body, dict) else {})
        except (BrokenPipeError, ConnectionResetError):
            pass  # the client gave up (deadline) before the answer


class _Server(http.server.ThreadingHTTPServer):
    daemon_threads = True
    owner: ChatServer
    stopping: threading.Event


class ChatServer:
    """A scriptable chat-completions server on ``127.0.0.1`` (an ephemeral port).

    Attributes:
      base_url: what to give a client as ``base_url``.
      requests: every request received, in order.
      default: the action once the script is used up.
      connections: TCP connections accepted so far.
    """

    def __init__(self, default: Action | None = None) -> None:
        self.default = default or answer("IDLE")
        self.requests: list[Request] = []
        self.connections = 0
        self._script: deque[Action] = deque()
        self._lock = threading.Lock()
        self._server = _Server(("127.0.0.1", 0), _Handler)
        self._server.owner = self
        self._server.stopping = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def base_url(self) -> str:
        host, port = self._server.server_address[:2]
        return f"http://{host}:{port}/v1"

    def script(self, *actions: Action) -> ChatServer:
        """Replace the script by these actions, one per request."""
        with self._lock:
            self._script = deque(actions)
        return self

    def _next(self) -> Action:
        with self._lock:
            return self._script.popleft() if self._script else self.default

    def _connected(self) -> None:
        with self._lock:
            self.connections += 1

    def _record(self, request: Request) -> None:
        with self._lock:
            self.requests.append(request)

    def start(self) -> ChatServer:
        # A short poll interval keeps shutdown (each test's teardown) quick.
        self._thread = threading.Thread(
            target=self._server.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True
        )
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving; stalled handlers return at once."""
        self._server.stopping.set()
        self._server.shutdown()
        self._server.server_close()

    def __enter__(self) -> ChatServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
