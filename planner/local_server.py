"""A local llama.cpp chat server in a child process that cannot outlive its owner.

:class:`LocalServer` starts llama.cpp's OpenAI-compatible HTTP server (the ``xllamacpp``
wheel) on 127.0.0.1, on a port the server picks, in a child process: a crash or a hang
of the model cannot take the control loop down, and stopping it is certain. The server
is pinned to the cores the caller does not use, where the machine has any (the
controller's core stays free). Startup is bounded: the child must report its address
and answer ``/health`` within ``startup_timeout_s``, or :class:`LocalServerError` says
why (the child's last log lines included).

The server stops on :meth:`LocalServer.close`, at interpreter exit, when the object is
garbage-collected, and when the parent dies in any way (the child watches its stdin and,
on Linux, asks the kernel for a signal on its parent's death).
"""

from __future__ import annotations

import atexit
import collections
import json
import logging
import os
import select
import subprocess
import sys
import tempfile
import threading
import time
import weakref
from collections.abc import Sequence
from pathlib import Path

from planner.local_models import LocalModel

log = logging.getLogger(__name__)

_CHILD = Path(__file__).with_name("_llama_child.py")


class LocalServerError(RuntimeError):
    """The local model server did not start, or is not running."""


def server_cpus() -> tuple[int, ...]:
    """Cores for the server: the machine's cores this process is not pinned to, or all
    of them when it is not pinned (then the server shares them). Empty where the
    platform has no affinity."""
    if not hasattr(os, "sched_getaffinity"):
        return ()
    every = set(range(os.cpu_count() or 1))
    free = every - set(os.sched_getaffinity(0))
    return tuple(sorted(free or every))


class _Tail:
    """The last lines the child wrote to its log file, for error messages."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def text(self, lines: int = 12) -> str:
        try:
            with self.path.open(errors="replace") as f:
                last = collections.deque(f, maxlen=lines)
        except OSError:
            return ""
        return "".join(last).rstrip()


def _stop(proc: subprocess.Popen, grace_s: float = 3.0) -> None:
    if proc.poll() is not None:
        return
    try:
        if proc.stdin is not None:
            proc.stdin.close()  # the child's normal way out
        proc.wait(grace_s)
    except (subprocess.TimeoutExpired, OSError):
        proc.terminate()
        try:
            proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class LocalServer:
    """llama.cpp's server for one model, in a child process.

    Args:
      model: the model (see :func:`planner.local_models.find_model`).
      threads: llama.cpp threads; default one per server core.
      n_ctx: context size [tokens].
      port: 0 (default) lets the server pick a free port.
      cpus: cores to pin the server to; default :func:`server_cpus` (the cores this
        process is not pinned to, where there are any).
      startup_timeout_s: limit for the child to report its address and answer
        ``/health`` [s].

    Raises:
      LocalServerError: when the server does not start within the limit (port taken,
        corrupt GGUF, missing ``xllamacpp``, ...), with the child's last log lines.

    Example (needs ``xllamacpp`` and a model package)::

        with LocalServer(find_model("smollm2")) as server:
            print(server.base_url)          # http://127.0.0.1:PORT/v1
    """

    def __init__(
        self,
        model: LocalModel,
        *,
        threads: int | None = None,
        n_ctx: int = 4096,
        port: int = 0,
        cpus: Sequence[int] | None = None,
        startup_timeout_s: float = 60.0,
    ) -> None:
        self.model = model
        self.cpus = tuple(server_cpus() if cpus is None else cpus)
        self.threads = int(threads) if threads is not None else max(1, len(self.cpus) or 1)
        if self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {threads}")
        if n_ctx < 256:
            raise ValueError(f"n_ctx must be at least 256 tokens, got {n_ctx}")
        self.n_ctx = int(n_ctx)
        self._log_dir = tempfile.TemporaryDirectory(prefix="mpcbuilder-llama-")
        self.log_path = Path(self._log_dir.name) / "server.log"
        self._tail = _Tail(self.log_path)
        self._lock = threading.Lock()
        self.address: str | None = None
        config = {
            "parent_pid": os.getpid(),
            "model_path": str(model.path),
            "alias": model.name,
            "port": int(port),
            "n_ctx": self.n_ctx,
            "threads": self.threads,
            "use_jinja": model.use_jinja,
            "chat_template": model.chat_template,
            "cpus": list(self.cpus),
        }
        t0 = time.monotonic()
        with self.log_path.open("wb") as log_file:
            self._proc = subprocess.Popen(
                [sys.executable, str(_CHILD), json.dumps(config)],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=log_file,
                close_fds=True,
            )
        self._finalizer = weakref.finalize(self, _stop, self._proc)
        atexit.register(self._finalizer)
        try:
            self.address = self._read_address(startup_timeout_s)
            self._wait_healthy(t0 + startup_timeout_s)
        except BaseException:
            self.close()
            raise
        self.startup_s = time.monotonic() - t0
        log.info(
            "local model %s served at %s (pid %d, cores %s, %d threads) in %.2f s",
            model.name,
            self.address,
            self._proc.pid,
            list(self.cpus) or "all",
            self.threads,
            self.startup_s,
        )

    # -- startup ------------------------------------------------------------------------

    def _failure(self, what: str) -> LocalServerError:
        code = self._proc.poll()
        exit_text = f" (exit code {code})" if code is not None else ""
        tail = self._tail.text()
        more = f"; its last log lines:\n{tail}" if tail else ""
        return LocalServerError(
            f"the local model server for {self.model.name!r} ({self.model.path}) {what}"
            f"{exit_text}{more}"
        )

    def _read_address(self, timeout_s: float) -> str:
        assert self._proc.stdout is not None
        fd = self._proc.stdout.fileno()
        deadline = time.monotonic() + timeout_s
        buffer = b""
        while b"\n" not in buffer:
            left = deadline - time.monotonic()
            if left <= 0:
                raise self._failure(f"did not report its address within {timeout_s:g} s")
            ready, _, _ = select.select([fd], [], [], min(left, 0.5))
            if ready:
                chunk = os.read(fd, 4096)
                if not chunk:
                    raise self._failure("exited before it was listening")
                buffer += chunk
        message = json.loads(buffer.split(b"\n", 1)[0])
        if "error" in message:
            raise self._failure(f"could not start: {message['error']}")
        return str(message["address"]).rstrip("/")

    def _wait_healthy(self, deadline: float) -> None:
        import httpx

        with httpx.Client(trust_env=False) as http:
            while True:
                if self._proc.poll() is not None:
                    raise self._failure("exited while loading the model")
                try:
                    if http.get(self.address + "/health", timeout=1.0).status_code == 200:
                        return
                except httpx.HTTPError:
                    pass
                if time.monotonic() >= deadline:
                    raise self._failure("did not answer /health in time")
                time.sleep(0.05)

    # -- running ------------------------------------------------------------------------

    @property
    def base_url(self) -> str:
        """The OpenAI-compatible API root, ``http://127.0.0.1:PORT/v1``."""
        return f"{self.address}/v1"

    @property
    def pid(self) -> int:
        """The child process's id."""
        return self._proc.pid

    @property
    def alive(self) -> bool:
        """Whether the child process is running."""
        return self._proc.poll() is None

    def exit_reason(self) -> str:
        """Why the server is gone: its exit code and last log lines."""
        return str(self._failure("is not running"))

    def close(self) -> None:
        """Stop the server (idempotent): close its stdin, then SIGTERM, then SIGKILL."""
        with self._lock:
            self._finalizer()
            atexit.unregister(self._finalizer)
            if self._proc.stdout is not None:
                self._proc.stdout.close()
            self._log_dir.cleanup()

    def __enter__(self) -> LocalServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "running" if self.alive else "stopped"
        return f"LocalServer(model={self.model.name!r}, address={self.address!r}, {state})"
