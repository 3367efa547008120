"""Asynchronous planning (beyond the paper, whose limitation is LVLM latency).

:class:`AsyncPlanner` runs any planner in a background thread. ``plan`` never waits: while
a decision is being made it returns a "keep the current task" decision (``fallback=True``,
``info["pending"]``); when the decision arrives, the next ``plan`` call adopts it and
records its age. Synchronous planning stays the default for experiments, as in the paper.
"""

from __future__ import annotations

import concurrent.futures
import logging
import time
from typing import Any

import numpy as np

from mpcbuilder.driving.commands import Command
from mpcbuilder.driving.feedback import Feedback
from mpcbuilder.driving.scene import Observation
from planner.base import Decision, Planner
from planner.client import ReplayMissError

log = logging.getLogger(__name__)


class AsyncPlanner:
    """Wraps a :class:`planner.base.Planner` so that the control loop never waits for it.

    A request is sent when none is in flight, with the observation and feedback of that
    call. An arrived decision is adopted by the next call, and the request after it waits
    one more call, so that it carries MPC Builder's feedback on the adopted command.

    Args:
      planner: the planner to run in the background.
      initial_command: the task at the start of an episode.

    Example:
      >>> from planner.lvlm import LVLMPlanner
      >>> from planner.client import ChatClient
      >>> inner = LVLMPlanner(ChatClient("http://127.0.0.1:9/v1", "m", api_key_env="NONE"))
      >>> with AsyncPlanner(inner) as planner:
      ...     planner.current_command
      <Command.IDLE: 'IDLE'>
    """

    def __init__(self, planner: Planner, *, initial_command: Command = Command.IDLE) -> None:
        self.planner = planner
        self.initial_command = initial_command
        self._pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="planner")
        self._future: concurrent.futures.Future[Decision] | None = None
        self._sent_wall = self._sent_sim = 0.0
        self._current = initial_command
        self._ages: list[float] = []
        self._sim_ages: list[float] = []
        self._pending_steps = 0

    def __enter__(self) -> AsyncPlanner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def current_command(self) -> Command:
        """The last adopted command."""
        return self._current

    @property
    def in_flight(self) -> bool:
        """Whether a decision is being made in the background."""
        return self._future is not None and not self._future.done()

    def close(self) -> None:
        """Stop the worker (after the decision in flight, bounded by its deadline), then
        close the wrapped planner when it has ``close`` (a connection, a local server)."""
        self._pool.shutdown(wait=True, cancel_futures=True)
        close = getattr(self.planner, "close", None)
        if close is not None:
            close()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the decision in flight has arrived; True if none is pending then."""
        if self._future is None:
            return True
        try:
            self._future.exception(timeout=timeout)
        except concurrent.futures.TimeoutError:
            return False
        return True

    def reset(self, seed: int | None = None) -> None:
        """Start an episode: wait out and drop the decision in flight, reset the planner."""
        if self._future is not None:
            self.wait()
            self._future = None
        self.planner.reset(seed)
        self._current = self.initial_command
        self._ages.clear()
        self._sim_ages.clear()
        self._pending_steps = 0

    def _result(self) -> Decision:
        assert self._future is not None
        try:
            return self._future.result()
        except ReplayMissError:
            raise
        except Exception as err:  # the wrapped planner's fault must not stop the car
            log.exception("background planner failed")
            reason = f"{type(err).__name__}: {err}"
            return Decision(
                self._current,
                f"fallback (internal): {reason}; keeping the current task {self._current.value}",
                True,
                {"failure": "internal", "reason": reason},
            )

    def plan(
        self, observation: Observation, feedback: Feedback | None, menu: Any = None
    ) -> Decision:
        """Adopt an arrived decision, or keep the current task; never blocks.

        ``menu`` (MPC Builder's feasibility menu) goes to the wrapped planner with the
        request it belongs to.

        Returns:
          The arrived decision, its ``info`` extended by ``age_s`` (wall-clock time since
          its request was sent) and ``age_sim_s`` (simulation time since the observation
          it was made from); or, while none has arrived, the current task with
          ``fallback=True`` and ``info["pending"] = True``.
        """
        now = time.monotonic()
        if self._future is not None and self._future.done():
            decision = self._result()
            self._future = None
            age, sim_age = now - self._sent_wall, float(observation.time) - self._sent_sim
            self._ages.append(age)
            self._sim_ages.append(sim_age)
            if not decision.fallback:
                self._current = decision.command
            info = {**decision.info, "asynchronous": True, "age_s": age, "age_sim_s": sim_age}
            return Decision(decision.command, decision.rationale, decision.fallback, info)
        if self._future is None:
            self._sent_wall, self._sent_sim = now, float(observation.time)
            args = (observation, feedback) if menu is None else (observation, feedback, menu)
            self._future = self._pool.submit(self.planner.plan, *args)
        self._pending_steps += 1
        waiting = now - self._sent_wall
        return Decision(
            self._current,
            f"waiting for the planner ({waiting:.2f} s); keeping the current task "
            f"{self._current.value}",
            True,
            {"asynchronous": True, "pending": True, "failure": None, "in_flight_s": waiting},
        )

    def episode_stats(self) -> dict[str, Any]:
        """The wrapped planner's accounting plus the adopted decisions' ages."""
        inner = getattr(self.planner, "episode_stats", None)
        stats = dict(inner()) if callable(inner) else {}
        ages, sim_ages = np.asarray(self._ages), np.asarray(self._sim_ages)
        stats["asynchronous"] = {
            "adopted": int(ages.size),
            "pending_steps": self._pending_steps,
            "age_s_mean": float(ages.mean()) if ages.size else 0.0,
            "age_s_max": float(ages.max()) if ages.size else 0.0,
            "age_sim_s_mean": float(sim_ages.mean()) if sim_ages.size else 0.0,
            "age_sim_s_max": float(sim_ages.max()) if sim_ages.size else 0.0,
        }
        return stats
