"""A real, scriptable OpenAI chat-completions server on 127.0.0.1, for tests.

Standard library only, so any test (the planner's, the closed-loop highway test) can use
it, directly or through the ``chat_server`` fixture of ``tests/planner/conftest.py``::

    with ChatServer() as server:
        server.script(answer("IDLE"), status(429, retry_after="1"), answer("LANE_LEFT"))
        client = ChatClient(server.base_url, "test-model", ...)

Each request to ``POST .../chat/completions`` takes the next action of the script; when
the script is used up, ``server.default`` answers. Every request is kept in
``server.requests`` (path, headers, parsed JSON body).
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


def completion(content: str | None, *, usage: tuple[int, int] = (120, 30)) -> dict[str, Any]:
    """A chat-completions response body carrying ``content``."""
    return {
        "id": "chatcmpl-test",
        "object": "chat.completion",
        "model": "test-model",
        "choices": [
            {
                "index": 0,
                "message": {"role": "assistant", "content": content},
                "finish_reason": "stop",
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


def text(content: str | None, *, usage: tuple[int, int] = (120, 30)) -> Action:
    """Answer 200 with this assistant content (prose, broken JSON, anything)."""

    def act(handler: _Handler, body: dict[str, Any]) -> None:
        _send(handler, 200, json.dumps(completion(content, usage=usage)).encode())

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


def status(code: int, *, retry_after: str | None = None, message: str = "error") -> Action:
    """Answer with an HTTP error status (and ``Retry-After`` if given)."""

    def act(handler: _Handler, body: dict[str, Any]) -> None:
        headers = {"Retry-After": retry_after} if retry_after is not None else None
        payload = json.dumps({"error": {"message": message, "code": code}}).encode()
        _send(handler, code, payload, headers)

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
    server: _Server

    def log_message(self, format: str, *args: Any) -> None:  # keep test output clean
        pass

    def do_POST(self) -> None:
        length = int(self.headers.get("Content-Length", 0))
        raw = self.rfile.read(length)
        try:
            body = json.loads(raw)
        except json.JSONDecodeError:
            body = None
        self.server.owner._record(Request(self.path, dict(self.headers.items()), body))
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
    """

    def __init__(self, default: Action | None = None) -> None:
        self.default = default or answer("IDLE")
        self.requests: list[Request] = []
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
