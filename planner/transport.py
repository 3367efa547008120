"""A private event loop in a daemon thread, with one ``httpx.AsyncClient`` on it.

Why: a chat client called from synchronous code, from a notebook's running loop and from
a planner's worker thread alike must still keep one connection alive across decisions;
an ``AsyncClient`` belongs to one loop, so the client owns a loop of its own.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import itertools
import logging
import threading
from collections.abc import Coroutine
from typing import Any

log = logging.getLogger(__name__)

_thread_ids = itertools.count(1)


class Transport:
    """A private event loop in a daemon thread, and one ``httpx.AsyncClient`` used on it.

    Closing stops the loop; the thread then closes the httpx client, cancels what is still
    running and closes the loop itself, so closing works from any thread, the loop's own
    (a finalizer run by the garbage collector there) included.
    """

    def __init__(self, http: Any) -> None:
        self.http = http
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(
            target=self._serve, name=f"chat-client-{next(_thread_ids)}", daemon=True
        )
        self.thread.start()

    def _serve(self) -> None:
        loop = self.loop
        asyncio.set_event_loop(loop)
        try:
            loop.run_forever()
        finally:
            try:
                tasks = asyncio.all_tasks(loop)
                for task in tasks:
                    task.cancel()
                loop.run_until_complete(asyncio.gather(*tasks, return_exceptions=True))
                loop.run_until_complete(self.http.aclose())
                loop.run_until_complete(loop.shutdown_asyncgens())
            except Exception:  # pragma: no cover - best effort at shutdown
                log.debug("closing the chat client's loop failed", exc_info=True)
            finally:
                # Not shutdown_default_executor: a hung DNS lookup there would block us;
                # close() lets that thread go.
                loop.close()

    def submit(self, coro: Coroutine[Any, Any, Any]) -> concurrent.futures.Future[Any]:
        try:
            return asyncio.run_coroutine_threadsafe(coro, self.loop)
        except RuntimeError:  # the loop is closed
            coro.close()
            raise

    def close(self, timeout: float = 2.0) -> None:
        try:
            self.loop.call_soon_threadsafe(self.loop.stop)
        except RuntimeError:  # already closed
            return
        if threading.current_thread() is not self.thread:
            self.thread.join(timeout)
