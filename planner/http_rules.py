"""How to read a server's error reply: retry or not, how long to wait, what it says.

OpenAI's own python client's rules (408, 409, 429 and 5xx are retried; ``x-should-retry``
overrides; ``Retry-After-Ms`` before ``Retry-After``), plus the bodies that say the
request itself cannot be served, where retrying cannot help.
"""

from __future__ import annotations

import email.utils
import json
import re
import time
from collections.abc import Mapping
from typing import Any

# A 4xx/5xx body that says the request itself cannot be served: retrying cannot help.
UNSUPPORTED = re.compile(
    r"not supported|unsupported|does not support|doesn't support|not implemented"
    r"|is not a multi-?modal model",  # vLLM's answer to an image for a text model
    re.IGNORECASE,
)
#: Words of an error body that is about the structured-output request field.
FORMAT_WORDS = re.compile(r"response_format|json|schema|format|grammar|structured", re.I)


def retry_after(headers: Mapping[str, str]) -> float | None:
    """Seconds to wait from ``Retry-After-Ms`` or ``Retry-After`` (seconds or an HTTP
    date), as OpenAI's own client reads them."""
    value = headers.get("retry-after-ms")
    if value:
        try:
            return max(0.0, float(value) / 1000)
        except ValueError:
            pass
    value = headers.get("retry-after")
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


def should_retry(status: int, headers: Mapping[str, str]) -> bool:
    """Whether an error status is worth another try (OpenAI's python client's rule)."""
    hint = headers.get("x-should-retry")
    if hint in ("true", "false"):
        return hint == "true"
    return status in (408, 409, 429) or status >= 500


def error_fields(text: str) -> tuple[str, Any, Any]:
    """The ``(message, param, code)`` of an OpenAI-style error body; the text as the
    message when it is not one."""
    try:
        data = json.loads(text)
    except ValueError:
        return text, None, None
    error = data.get("error") if isinstance(data, dict) else None
    if isinstance(error, dict):
        return str(error.get("message") or text), error.get("param"), error.get("code")
    if isinstance(error, str):
        return error, None, None
    return text, None, None


def snippet(text: str, limit: int = 200) -> str:
    """A server's error text on one line, for messages and logs."""
    return " ".join(text.split())[:limit]
