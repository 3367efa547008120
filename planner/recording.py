"""Record LVLM exchanges to JSONL and replay them offline, bit for bit.

A request is keyed by :func:`request_key`: a SHA-256 over the model and sampling
parameters, the ``response_format`` asked for and the messages, images included. Images
count by their pixels (the PNG's header and decompressed scanlines), not by the
compressed bytes, so a different zlib build does not change the key.

Each JSONL line is one exchange: the key, the parameters the request was answered with,
the messages (images elided to their hash unless ``store_images``), the response
(content, usage, finish reason, retries, latency) or the error it ended in, and the HTTP
attempts it took (``"attempts"``: status, fault, time and the text that came back, cut;
see :class:`planner.client.Attempt`), so that a runaway reply, a retried 5xx or a
timeout can be looked at afterwards. Errors are replayed too, so an episode with a
timeout in it replays with the same fallback. Nothing from the HTTP layer but the
attempts' bodies is written: no headers, and the API key is redacted wherever it occurs.
Recordings from before ``"attempts"`` (version 1) replay as they did.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import json
import struct
import threading
import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from planner.client import (
    Attempt,
    ChatBackend,
    ChatError,
    ChatResult,
    Messages,
    ReplayMissError,
)
from planner.lvlm import LVLMPlanner

_PNG_URL = "data:image/png;base64,"
_VERSION = 2  # 2: with "attempts"


def _png_pixels_digest(png: bytes) -> str | None:
    """SHA-256 of a PNG's IHDR and decompressed IDAT data, or None if it is not one."""
    if png[:8] != b"\x89PNG\r\n\x1a\n":
        return None
    pos, ihdr, idat = 8, b"", []
    try:
        while pos + 8 <= len(png):
            (length,) = struct.unpack(">I", png[pos : pos + 4])
            tag, data = png[pos + 4 : pos + 8], png[pos + 8 : pos + 8 + length]
            if tag == b"IHDR":
                ihdr = data
            elif tag == b"IDAT":
                idat.append(data)
            pos += 12 + length
        pixels = zlib.decompress(b"".join(idat))
    except (struct.error, zlib.error):
        return None
    return hashlib.sha256(ihdr + pixels).hexdigest()


def _image_digest(url: str) -> str:
    if url.startswith(_PNG_URL):
        try:
            digest = _png_pixels_digest(base64.b64decode(url[len(_PNG_URL) :], validate=True))
        except (binascii.Error, ValueError):
            digest = None
        if digest is not None:
            return "png-pixels:" + digest
    return "url:" + hashlib.sha256(url.encode()).hexdigest()


def _canonical(messages: Messages) -> list[Any]:
    """The messages with each image replaced by its digest."""
    out = []
    for message in messages:
        content = message.get("content")
        if isinstance(content, list):
            parts = []
            for part in content:
                if isinstance(part, Mapping) and part.get("type") == "image_url":
                    url = part.get("image_url", {}).get("url", "")
                    parts.append({"type": "image_url", "image": _image_digest(url)})
                else:
                    parts.append(part)
            message = {**message, "content": parts}
        out.append(message)
    return out


def request_key(
    params: Mapping[str, Any],
    messages: Messages,
    response_format: Mapping[str, Any] | None = None,
) -> str:
    """The recording key of a chat request.

    Example:
      >>> msgs = [{"role": "user", "content": "hi"}]
      >>> request_key({"model": "m"}, msgs) == request_key({"model": "m"}, list(msgs))
      True
      >>> request_key({"model": "m"}, msgs) == request_key({"model": "n"}, msgs)
      False
    """
    canonical = {
        "params": dict(params),
        "response_format": response_format,
        "messages": _canonical(messages),
    }
    text = json.dumps(canonical, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


class RecordingClient:
    """Wraps a backend and appends every exchange to a JSONL file.

    The parameters (and so the key) are read from the inner backend after each exchange:
    a client that adapted to its server during it (``max_completion_tokens``, no
    ``temperature``) records what it actually sent.

    Args:
      inner: the backend that answers (usually a :class:`planner.client.ChatClient`).
      path: the JSONL file; appended to, created with its folder if missing.
      store_images: keep the images' data URLs in the file (self-contained, larger);
        by default only their digests are stored.
    """

    def __init__(self, inner: ChatBackend, path: str | Path, *, store_images: bool = False):
        self.inner = inner
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.store_images = store_images
        self._lock = threading.Lock()

    @property
    def params(self) -> dict[str, Any]:
        return self.inner.params

    @property
    def deadline_s(self) -> float | None:
        """The inner backend's default deadline, if it has one."""
        return getattr(self.inner, "deadline_s", None)

    def close(self) -> None:
        """Close the inner backend when it has ``close``."""
        close = getattr(self.inner, "close", None)
        if close is not None:
            close()

    def _write(self, record: dict[str, Any]) -> None:
        line = json.dumps(record, ensure_ascii=False, separators=(",", ":"))
        redact = getattr(self.inner, "redact", None)
        if redact is not None:  # belt and braces: the key has no business in here
            line = redact(line)
        with self._lock, self.path.open("a", encoding="utf-8") as f:
            f.write(line + "\n")

    def complete(
        self,
        messages: Messages,
        *,
        response_format: Mapping[str, Any] | None = None,
        deadline_s: float | None = None,
    ) -> ChatResult:
        """Answer through the inner backend and record the exchange (or its error)."""
        try:
            result = self.inner.complete(
                messages, response_format=response_format, deadline_s=deadline_s
            )
        except ChatError as err:
            record = self._record(messages, response_format)
            record["error"] = {
                "kind": err.kind,
                "message": str(err),
                "retries": err.retries,
                "status": err.status,
            }
            record["attempts"] = [a.to_dict() for a in err.attempts]
            self._write(record)
            raise
        record = self._record(messages, response_format)
        record["response"] = {
            "content": result.content,
            "prompt_tokens": result.prompt_tokens,
            "completion_tokens": result.completion_tokens,
            "cached_tokens": result.cached_tokens,
            "finish_reason": result.finish_reason,
            "retries": result.retries,
            "latency_s": result.latency_s,
            "response_format_used": result.response_format_used,
        }
        record["attempts"] = [a.to_dict() for a in result.attempts]
        self._write(record)
        return result

    def _record(
        self, messages: Messages, response_format: Mapping[str, Any] | None
    ) -> dict[str, Any]:
        params = self.inner.params  # after the exchange: what the answered request carried
        return {
            "v": _VERSION,
            "key": request_key(params, messages, response_format),
            "params": params,
            "response_format": response_format,
            "messages": list(messages) if self.store_images else _canonical(messages),
        }


class ReplayClient:
    """Serves the answers of a recording; makes no network call.

    A request recorded several times is answered in recorded order, the last answer
    repeating once they are used up.

    Args:
      path: a JSONL file written by :class:`RecordingClient`.
      model: pick this model's records (needed only when the file holds several
        parameter sets).

    Raises:
      FileNotFoundError: if the recording does not exist.
      ValueError: if the file holds several parameter sets and ``model`` does not pick one.
    """

    def __init__(self, path: str | Path, *, model: str | None = None) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"no recording at {self.path}")
        self._records: dict[str, list[dict[str, Any]]] = {}
        self._served: dict[str, int] = {}
        param_sets: dict[str, dict[str, Any]] = {}
        with self.path.open(encoding="utf-8") as f:
            for n, line in enumerate(f, start=1):
                if not line.strip():
                    continue
                try:
                    record = json.loads(line)
                except json.JSONDecodeError as err:
                    raise ValueError(f"{self.path}:{n} is not JSON: {err}") from None
                if model is not None and record["params"].get("model") != model:
                    continue
                param_sets[json.dumps(record["params"], sort_keys=True)] = record["params"]
                self._records.setdefault(record["key"], []).append(record)
        if len(param_sets) > 1:
            models = sorted({str(p.get("model")) for p in param_sets.values()})
            raise ValueError(
                f"{self.path} holds {len(param_sets)} parameter sets (models {models}); "
                "pass model= to pick one"
            )
        self._params = next(iter(param_sets.values()), {"model": model})
        self._lock = threading.Lock()

    @property
    def params(self) -> dict[str, Any]:
        return dict(self._params)

    def __len__(self) -> int:
        return sum(len(v) for v in self._records.values())

    def close(self) -> None:
        """Nothing to release (for symmetry with the live backends)."""

    def complete(
        self,
        messages: Messages,
        *,
        response_format: Mapping[str, Any] | None = None,
        deadline_s: float | None = None,
    ) -> ChatResult:
        """The recorded answer to this request (or its recorded error).

        Raises:
          ReplayMissError: naming the key, if the request is not in the recording.
          ChatError: if the recorded exchange ended in one.
        """
        del deadline_s  # nothing to wait for
        key = request_key(self._params, messages, response_format)
        with self._lock:
            records = self._records.get(key)
            if records is None:
                raise ReplayMissError(
                    key,
                    f"request {key} is not in the recording {self.path} ({len(self)} exchanges "
                    f"of model {self._params.get('model')!r}): the prompt, the observation, "
                    "the model or its sampling parameters differ from the recorded run",
                )
            i = self._served.get(key, 0)
            self._served[key] = i + 1
        record = records[min(i, len(records) - 1)]
        attempts = tuple(Attempt.from_dict(a) for a in record.get("attempts", ()))
        if "error" in record:
            e = record["error"]
            raise ChatError(
                e["kind"],
                e["message"],
                retries=e["retries"],
                status=e["status"],
                attempts=attempts,
            )
        r = record["response"]
        return ChatResult(
            content=r["content"],
            prompt_tokens=r["prompt_tokens"],
            completion_tokens=r["completion_tokens"],
            cached_tokens=r.get("cached_tokens", 0),
            retries=r["retries"],
            latency_s=r["latency_s"],
            finish_reason=r["finish_reason"],
            response_format_used=r["response_format_used"],
            replayed=True,
            attempts=attempts,
        )


class ReplayPlanner(LVLMPlanner):
    """An :class:`planner.lvlm.LVLMPlanner` answering from a recording, offline.

    It must build the same prompts as the recorded run: give it the same prompt
    options (safety, vision, commands, ...) and structured-output mode.

    Args:
      recording: the JSONL file.
      model: see :class:`ReplayClient`.
      **kwargs: as for :class:`planner.lvlm.LVLMPlanner`.
    """

    def __init__(self, recording: str | Path, *, model: str | None = None, **kwargs: Any):
        super().__init__(ReplayClient(recording, model=model), **kwargs)
