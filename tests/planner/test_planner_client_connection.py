"""The ChatClient's one kept-alive connection and its loop thread: reuse, closing, and
use from a running event loop and from several threads."""

import asyncio
import concurrent.futures
import gc
import threading
import time

import pytest
from chat_server import answer, stall
from conftest import KEY_ENV

from planner.client import ChatClient, ChatError

MESSAGES = [{"role": "system", "content": "s"}, {"role": "user", "content": "u"}]


def loop_threads() -> set[threading.Thread]:
    return {t for t in threading.enumerate() if t.name.startswith("chat-client-")}


def test_sequential_requests_reuse_one_connection(chat_server, make_client):
    client = make_client()
    for _ in range(5):
        client.complete(MESSAGES)
    assert len(chat_server.requests) == 5
    assert chat_server.connections == 1
    assert len({r.port for r in chat_server.requests}) == 1


def test_works_from_inside_a_running_loop(chat_server, make_client):
    chat_server.script(answer("LANE_LEFT"), answer("IDLE"))
    client = make_client()

    async def notebook_cell():
        return [client.complete(MESSAGES).content for _ in range(2)]

    first, second = asyncio.run(notebook_cell())
    assert "LANE_LEFT" in first and "IDLE" in second
    client.complete(MESSAGES)  # and from plain code again, on the same connection
    assert chat_server.connections == 1


def test_several_threads_share_the_client(chat_server, make_client):
    chat_server.default = stall(0.1, then=answer("IDLE"))  # so that requests overlap
    client = make_client()
    with concurrent.futures.ThreadPoolExecutor(4) as pool:
        results = list(pool.map(lambda _: client.complete(MESSAGES), range(8)))
    assert all("IDLE" in r.content and r.retries == 0 for r in results)
    assert len(chat_server.requests) == 8
    assert chat_server.connections <= 4  # the second four reuse the first four's


def test_close_is_idempotent_and_a_later_request_reopens(chat_server, make_client):
    before = loop_threads()
    client = make_client()
    client.complete(MESSAGES)
    (thread,) = loop_threads() - before
    client.close()
    client.close()
    assert not thread.is_alive()
    client.complete(MESSAGES)
    assert chat_server.connections == 2
    client.close()
    assert loop_threads() - before == set()


def test_context_manager(chat_server, make_client):
    before = loop_threads()
    with make_client() as client:
        client.complete(MESSAGES)
        assert len(loop_threads() - before) == 1
    assert loop_threads() - before == set()


def test_a_dropped_client_is_closed(chat_server, api_key):
    before = loop_threads()
    client = ChatClient(chat_server.base_url, "m", api_key_env=KEY_ENV, trust_env=False)
    client.complete(MESSAGES)
    (thread,) = loop_threads() - before
    del client
    gc.collect()
    thread.join(2.0)
    assert not thread.is_alive()


def test_close_during_a_request_fails_it(chat_server, make_client):
    chat_server.script(stall(10))
    client = make_client(deadline_s=5.0)
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        pending = pool.submit(client.complete, MESSAGES)
        while not chat_server.requests:
            time.sleep(0.01)
        start = time.monotonic()
        client.close()
        with pytest.raises(ChatError) as err:
            pending.result(timeout=2.0)
    assert time.monotonic() - start < 1.0
    assert err.value.kind == "connection" and "closed" in str(err.value)
    assert [(a.error, a.note) for a in err.value.attempts] == [("connection", "cut by close()")]
