"""What a server rejects, adapted to once: the token-limit field, the temperature, the
structured-output field.

A 400/422 naming ``max_tokens`` switches a client to ``max_completion_tokens`` (or back),
one naming a non-default ``temperature`` drops it, and any other 400/422 while
``response_format`` was sent resends without it — unless the body says something else is
unsupported (an image to a text model), which is not the request's shape to fix.
"""

from __future__ import annotations

import logging
import re
from typing import Any, Literal

from planner.http_rules import FORMAT_WORDS, UNSUPPORTED, error_fields

log = logging.getLogger("planner.client")

TokenLimitParam = Literal["max_tokens", "max_completion_tokens"]
TOKEN_PARAMS: tuple[TokenLimitParam, TokenLimitParam] = ("max_tokens", "max_completion_tokens")


def adapt_request(
    client: Any, status: int, text: str, send_format: bool, adapted: set[str]
) -> str | None:
    """Adapt ``client``'s requests to a 400/422 that rejects one of their fields; what
    was done, or None. Each adaptation happens at most once per call, so that contradicting
    advice cannot loop."""
    if status not in (400, 422):
        return None
    message, param, code = error_fields(text)
    sent = client.token_limit_param
    other = TOKEN_PARAMS[1 - TOKEN_PARAMS.index(sent)]

    def rejects(field: str) -> bool:
        # OpenAI names the field; others only write it ("... Use 'max_tokens' instead"
        # names the one wanted, not the one rejected).
        if param:
            return param == field
        return field in message and not re.search(rf"use\W+{field}", message, re.I)

    if (
        "tokens" not in adapted
        and rejects(sent)
        and (other in message or UNSUPPORTED.search(message))
    ):
        adapted.add("tokens")
        client.token_limit_param = other
        client._warn_once(
            "tokens", "%s rejects %s; sending %s from now on", client.url, sent, other
        )
        return f"resent with {other}"
    if (
        "temperature" not in adapted
        and client.temperature is not None
        and rejects("temperature")
        and (code == "unsupported_value" or UNSUPPORTED.search(message))
    ):
        adapted.add("temperature")
        client.temperature = None
        client._warn_once(
            "temperature", "%s takes only its default temperature; sending none", client.url
        )
        return "resent without temperature"
    if (
        send_format
        and "response_format" not in adapted
        and not (UNSUPPORTED.search(message) and not FORMAT_WORDS.search(message))
    ):
        # Servers without structured output reject the field: resend at once without
        # it (not a retry), and keep it off if that works. Not when the body says that
        # something else is unsupported (an image to a text model).
        adapted.add("response_format")
        log.info("HTTP %d with response_format; resending without it", status)
        return "resent without response_format"
    return None
