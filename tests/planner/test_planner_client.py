import json
import logging
import time

import pytest
from chat_server import (
    NO_MAX_TOKENS,
    _send,
    answer,
    close,
    error,
    invalid_body,
    reasoning_model,
    reject_response_format,
    stall,
    status,
    text,
    text_only_model,
)

from planner.client import ChatClient, ChatError
from planner.parse import response_format

MESSAGES = [{"role": "system", "content": "s"}, {"role": "user", "content": "u"}]
SCHEMA = response_format("json_schema")
IMAGE_MESSAGES = [
    {"role": "system", "content": "s"},
    {
        "role": "user",
        "content": [
            {"type": "text", "text": "u"},
            {"type": "image_url", "image_url": {"url": "data:image/png;base64,AAAA"}},
        ],
    },
]


def test_well_formed_request_and_answer(chat_server, make_client, api_key):
    chat_server.script(answer("LANE_LEFT", usage=(321, 45)))
    client = make_client(temperature=0.3, max_tokens=77, extra_body={"seed": 7})
    result = client.complete(MESSAGES, response_format=SCHEMA)
    assert json.loads(result.content)["command"] == "LANE_LEFT"
    assert (result.prompt_tokens, result.completion_tokens, result.retries) == (321, 45, 0)
    assert result.finish_reason == "stop" and result.response_format_used
    (request,) = chat_server.requests
    assert request.path == "/v1/chat/completions"
    assert request.headers["Authorization"] == f"Bearer {api_key}"
    assert request.body["model"] == "test-model" and request.body["messages"] == MESSAGES
    assert (request.body["temperature"], request.body["max_tokens"], request.body["seed"]) == (
        0.3,
        77,
        7,
    )
    assert request.body["response_format"] == SCHEMA


def test_429_retry_after_is_honoured(chat_server, make_client):
    chat_server.script(status(429, retry_after="1"), answer("IDLE"))
    start = time.monotonic()
    result = make_client(deadline_s=3.0).complete(MESSAGES)
    assert result.retries == 1
    assert time.monotonic() - start >= 0.95  # waited Retry-After, not the 20 ms backoff
    assert len(chat_server.requests) == 2


def test_retry_after_past_the_deadline_gives_up_at_once(chat_server, make_client):
    chat_server.script(status(503, retry_after="30"))
    start = time.monotonic()
    with pytest.raises(ChatError) as err:
        make_client(deadline_s=1.0).complete(MESSAGES)
    assert time.monotonic() - start < 0.5
    assert err.value.kind == "timeout" and "deadline" in str(err.value) and err.value.status == 503


def test_500_three_times_then_success(chat_server, make_client):
    chat_server.script(status(500), status(502), status(500), answer("LANE_RIGHT"))
    result = make_client(max_retries=3).complete(MESSAGES)
    assert result.retries == 3 and "LANE_RIGHT" in result.content
    assert len(chat_server.requests) == 4


def test_500_until_retries_run_out(chat_server, make_client):
    chat_server.default = status(500)
    with pytest.raises(ChatError) as err:
        make_client(max_retries=2).complete(MESSAGES)
    assert (err.value.kind, err.value.retries, err.value.status) == ("http", 2, 500)
    assert "after 2 retries" in str(err.value)
    assert len(chat_server.requests) == 3


def test_backoff_grows_with_jitter():
    client = ChatClient(
        "http://127.0.0.1:9", "m", api_key_env="NO_SUCH_VAR", backoff_s=1.0, backoff_max_s=5.0
    )
    for retry, full in enumerate([1.0, 2.0, 4.0, 5.0, 5.0]):
        delays = [client.backoff(retry) for _ in range(50)]
        assert all(full / 2 <= d <= full for d in delays) and len(set(delays)) > 1


def test_closed_connection_is_retried(chat_server, make_client):
    chat_server.script(close(), answer("IDLE"))
    assert make_client().complete(MESSAGES).retries == 1
    chat_server.default = close()
    with pytest.raises(ChatError) as err:
        make_client(max_retries=1).complete(MESSAGES)
    assert err.value.kind == "connection" and err.value.retries == 1


def test_stall_is_cut_by_the_deadline(chat_server, make_client):
    chat_server.script(stall(10))
    start = time.monotonic()
    with pytest.raises(ChatError) as err:
        make_client(timeout_s=5.0, deadline_s=0.5).complete(MESSAGES)
    elapsed = time.monotonic() - start
    assert err.value.kind == "timeout" and 0.45 <= elapsed < 0.8


def test_slow_attempt_is_retried_within_the_deadline(chat_server, make_client):
    chat_server.script(stall(10), answer("LANE_LEFT"))
    result = make_client(timeout_s=0.3, deadline_s=2.0).complete(MESSAGES)
    assert result.retries == 1 and "LANE_LEFT" in result.content


def test_rejected_response_format_falls_back_and_sticks(chat_server, make_client):
    chat_server.default = reject_response_format(answer("IDLE"))
    client = make_client()
    result = client.complete(MESSAGES, response_format=SCHEMA)
    assert not result.response_format_used and result.retries == 0
    assert not client.response_format_supported
    client.complete(MESSAGES, response_format=SCHEMA)
    sent = ["response_format" in r.body for r in chat_server.requests]
    assert sent == [True, False, False]


def test_invalid_body_and_client_errors_are_not_retried(chat_server, make_client):
    chat_server.script(invalid_body())
    with pytest.raises(ChatError) as err:
        make_client().complete(MESSAGES)
    assert err.value.kind == "malformed"
    chat_server.script(status(401, message="bad key"))
    with pytest.raises(ChatError) as err:
        make_client().complete(MESSAGES)
    assert (err.value.kind, err.value.status, err.value.retries) == ("http", 401, 0)
    assert len(chat_server.requests) == 2


def test_empty_content(chat_server, make_client):
    chat_server.script(text(None))
    assert make_client().complete(MESSAGES).content == ""


def test_no_key_no_authorization_header(chat_server, monkeypatch):
    monkeypatch.delenv("MPCBUILDER_UNSET_KEY", raising=False)
    client = ChatClient(
        chat_server.base_url + "/", "m", api_key_env="MPCBUILDER_UNSET_KEY", trust_env=False
    )
    client.complete(MESSAGES)
    assert "Authorization" not in chat_server.requests[0].headers
    assert chat_server.requests[0].path == "/v1/chat/completions"


def echo_authorization(handler, body):
    """A hostile server: puts the caller's credentials into its error and its answer."""
    auth = handler.headers.get("Authorization", "")
    _send(handler, 500, json.dumps({"error": f"who sent {auth}?"}).encode())


def test_key_never_in_logs_errors_or_repr(chat_server, make_client, api_key, caplog):
    caplog.set_level(logging.DEBUG)  # httpx and httpcore included
    chat_server.script(
        echo_authorization,
        status(429, retry_after="0"),
        close(),
        text(f"your key is {api_key}; IDLE"),
    )
    client = make_client()
    result = client.complete(MESSAGES)
    assert api_key not in result.content and "***" in result.content
    chat_server.default = echo_authorization
    with pytest.raises(ChatError) as err:
        make_client(max_retries=1).complete(MESSAGES)
    assert api_key not in str(err.value) and "***" in str(err.value)
    assert chat_server.requests[0].headers["Authorization"] == f"Bearer {api_key}"
    assert caplog.records and api_key not in caplog.text
    assert api_key not in repr(client) and "<secret>" in repr(client)


@pytest.mark.parametrize("code", [408, 409])
def test_408_and_409_are_retried_honouring_retry_after(chat_server, make_client, code):
    chat_server.script(status(code, retry_after="0.3"), answer("IDLE"))
    start = time.monotonic()
    result = make_client().complete(MESSAGES)
    assert result.retries == 1 and time.monotonic() - start >= 0.28
    assert [(a.status, a.error) for a in result.attempts] == [(code, "http"), (200, None)]


def test_retry_after_ms_and_x_should_retry(chat_server, make_client):
    chat_server.script(status(429, headers={"retry-after-ms": "300"}), answer("IDLE"))
    start = time.monotonic()
    assert make_client().complete(MESSAGES).retries == 1
    assert time.monotonic() - start >= 0.28
    chat_server.script(status(400, headers={"x-should-retry": "true"}), answer("IDLE"))
    assert make_client().complete(MESSAGES).retries == 1
    chat_server.script(status(503, headers={"x-should-retry": "false"}))
    with pytest.raises(ChatError) as err:
        make_client().complete(MESSAGES)
    assert (err.value.kind, err.value.status, err.value.retries) == ("http", 503, 0)


def test_an_image_to_a_text_only_server_is_not_retried(chat_server, make_client):
    chat_server.default = text_only_model(answer("IDLE"))
    with pytest.raises(ChatError) as err:
        make_client().complete(IMAGE_MESSAGES, response_format=SCHEMA)
    assert (err.value.kind, err.value.status, err.value.retries) == ("unsupported", 500, 0)
    assert "image input is not supported" in str(err.value) and "mmproj" in str(err.value)
    assert len(chat_server.requests) == 1
    assert [(a.status, a.error) for a in err.value.attempts] == [(500, "unsupported")]
    assert "IDLE" in make_client().complete(MESSAGES).content  # text still goes


@pytest.mark.parametrize(
    "code, message",
    [
        (400, "This model does not support tool calls"),
        (422, "unsupported content type 'input_audio'"),
        (501, "audio input is not implemented"),
    ],
)
def test_unsupported_requests_fail_at_once(chat_server, make_client, code, message):
    chat_server.default = status(code, message=message)
    with pytest.raises(ChatError) as err:
        make_client().complete(MESSAGES)
    assert (err.value.kind, err.value.status, err.value.retries) == ("unsupported", code, 0)
    assert len(chat_server.requests) == 1


def test_a_reasoning_model_gets_its_parameters_once(chat_server, make_client, caplog):
    chat_server.default = reasoning_model(answer("IDLE"))
    client = make_client(temperature=0.0, max_tokens=300)
    result = client.complete(MESSAGES, response_format=SCHEMA)
    assert result.retries == 0 and result.response_format_used  # not taken for its rejection
    assert client.response_format_supported
    assert client.params == {"model": "test-model", "max_completion_tokens": 300}
    assert [(a.status, a.error) for a in result.attempts] == [
        (400, "rejected"),
        (400, "rejected"),
        (200, None),
    ]
    assert [a.note for a in result.attempts[:2]] == [
        "resent with max_completion_tokens",
        "resent without temperature",
    ]
    client.complete(MESSAGES, response_format=SCHEMA)
    sent = [
        ("max_tokens" in r.body, "temperature" in r.body, r.body.get("max_completion_tokens"))
        for r in chat_server.requests
    ]
    assert sent == [(True, True, None), (False, True, 300), (False, False, 300)] + [
        (False, False, 300)
    ]
    warnings = [r.message for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 2 and "max_completion_tokens" in warnings[0]
    assert "temperature" in warnings[1]


def test_a_server_that_wants_max_tokens_back(chat_server, make_client):
    wants_max_tokens = dict(
        NO_MAX_TOKENS,
        message="Unsupported parameter: 'max_completion_tokens'. Use 'max_tokens' instead.",
        param="max_completion_tokens",
    )
    chat_server.script(error(400, wants_max_tokens), answer("IDLE"))
    client = make_client(token_limit_param="max_completion_tokens", max_tokens=50)
    assert client.complete(MESSAGES).retries == 0
    assert client.token_limit_param == "max_tokens"
    assert chat_server.requests[1].body["max_tokens"] == 50


def test_contradicting_parameter_advice_does_not_loop(chat_server, make_client):
    chat_server.default = error(400, NO_MAX_TOKENS)  # whatever is sent
    with pytest.raises(ChatError) as err:
        make_client().complete(MESSAGES)
    assert (err.value.kind, err.value.status) == ("unsupported", 400)
    assert len(chat_server.requests) == 2


def test_token_limit_param_and_no_temperature(chat_server, make_client):
    client = make_client(temperature=None, token_limit_param="max_completion_tokens", max_tokens=55)
    client.complete(MESSAGES)
    body = chat_server.requests[0].body
    assert body["max_completion_tokens"] == 55
    assert "max_tokens" not in body and "temperature" not in body
    assert client.params == {"model": "test-model", "max_completion_tokens": 55}
    with pytest.raises(ValueError):
        make_client(token_limit_param="max_new_tokens")


def test_attempts_are_kept_redacted_and_cut(chat_server, make_client, api_key):
    chat_server.script(status(500, message=f"who is {api_key}?"), close(), text("x" * 5000))
    result = make_client().complete(MESSAGES)
    assert [(a.status, a.error) for a in result.attempts] == [
        (500, "http"),
        (None, "connection"),
        (200, None),
    ]
    first, second, last = result.attempts
    assert "who is ***?" in first.text and api_key not in first.text
    assert "RemoteProtocolError" in second.text
    assert last.text.startswith('{"id"') and last.text.endswith(" characters)")
    assert len(last.text) < 4100
    assert all(a.elapsed_s >= 0 for a in result.attempts)


def test_a_timeout_keeps_the_attempts_so_far(chat_server, make_client):
    chat_server.script(status(503), stall(10))
    with pytest.raises(ChatError) as err:
        make_client(deadline_s=0.5).complete(MESSAGES)
    assert err.value.kind == "timeout"
    assert [(a.status, a.error) for a in err.value.attempts] == [(503, "http"), (None, "timeout")]
    assert err.value.attempts[1].note == "cut by the deadline"
    assert 0.3 < err.value.attempts[1].elapsed_s < 0.6
