"""The LVLM task planner (paper Section IV-B): prompt, ask, parse; never stop the car.

Every fault (the deadline passing, HTTP errors once retries are spent, an empty, malformed,
ambiguous or hostile reply, a command outside the command set) gives a fallback decision:
the current task, ``fallback=True``, the reason in ``rationale``; it is logged and counted.
The MPC keeps executing its current task meanwhile (Section IV-A), so a control loop must
treat a fallback decision as "no new command", not re-issue it.
"""

from __future__ import annotations

import collections
import logging
import time
from typing import Any

from mpcbuilder.commands import Command
from mpcbuilder.report import Feedback, SwitchStatus
from mpcbuilder.scene import Observation
from planner.accounting import EpisodeStats
from planner.base import Decision
from planner.client import ChatBackend, ChatError, ReplayMissError
from planner.parse import ReplyError, StructuredOutput, parse_reply, response_format
from planner.prompt import MemoryEntry, PromptBuilder

log = logging.getLogger(__name__)


class LVLMPlanner:
    """A task planner backed by any OpenAI-compatible vision (or text) model.

    Args:
      backend: what answers the chat requests: a :class:`planner.client.ChatClient`, or
        a recorder / replayer from :mod:`planner.recording`.
      prompt: builds the messages; its ``commands`` are the command set.
      structured_output: the ``response_format`` mode asked for (``"json_schema"``,
        ``"json_object"`` or None); servers that reject it get prompt-only JSON.
      memory_size: how many past reasoning/decision pairs go back into the prompt.
      deadline_s: hard limit for one decision, retries included; None: the backend's.
      initial_command: the task at the start of an episode.

    Example:
      >>> from planner.client import ChatClient
      >>> planner = LVLMPlanner(ChatClient("http://127.0.0.1:9/v1", "m", api_key_env="NONE"))
      >>> planner.current_command
      <Command.IDLE: 'IDLE'>
    """

    def __init__(
        self,
        backend: ChatBackend,
        *,
        prompt: PromptBuilder | None = None,
        structured_output: StructuredOutput = "json_schema",
        memory_size: int = 3,
        deadline_s: float | None = None,
        initial_command: Command = Command.IDLE,
    ) -> None:
        self.backend = backend
        self.prompt = prompt if prompt is not None else PromptBuilder()
        self.commands = self.prompt.commands
        self.structured_output = structured_output
        self._response_format = response_format(structured_output, self.commands)
        self.memory_size = memory_size
        self.deadline_s = deadline_s
        self.initial_command = initial_command
        self.stats = EpisodeStats()
        self._memory: collections.deque[MemoryEntry] = collections.deque(maxlen=memory_size)
        self._current = self._previous = initial_command

    @property
    def current_command(self) -> Command:
        """The task the planner believes the MPC is executing."""
        return self._current

    @property
    def memory(self) -> tuple[MemoryEntry, ...]:
        """The in-context memory, oldest first."""
        return tuple(self._memory)

    def reset(self, seed: int | None = None) -> None:
        """Start an episode: clear memory and accounting.

        ``seed`` is unused: sampling happens on the server (for servers that honour it,
        give the client ``extra_body={"seed": n}``).
        """
        del seed
        self._memory.clear()
        self._current = self._previous = self.initial_command
        self.stats.reset()

    def episode_stats(self) -> dict[str, Any]:
        """The episode's accounting (see :class:`planner.accounting.EpisodeStats`)."""
        return {"model": self.backend.params.get("model"), **self.stats.summary()}

    def _note_feedback(self, feedback: Feedback | None) -> None:
        # A rejected command was never executed: MPC Builder went back to the previous task.
        if (
            feedback is not None
            and feedback.status is SwitchStatus.REJECTED
            and feedback.command is self._current
        ):
            self._current = self._previous

    def plan(self, observation: Observation, feedback: Feedback | None) -> Decision:
        """Ask the model for the next task command.

        Args:
          observation: the current scene (its image is sent in vision mode).
          feedback: MPC Builder's feedback about the last command, or None.

        Returns:
          The decision; ``info`` holds ``latency_s``, ``llm_latency_s``, ``retries``,
          ``prompt_tokens``, ``completion_tokens``, ``failure`` (None or its kind) and
          ``reason`` on failure.

        Raises:
          ReplayMissError: when replaying and the request is not in the recording.
        """
        start = time.monotonic()
        self._note_feedback(feedback)
        info: dict[str, Any] = {
            "time": float(observation.time),
            "failure": None,
            "retries": 0,
            "prompt_tokens": 0,
            "completion_tokens": 0,
        }
        try:
            messages = self.prompt.build(observation, feedback, self._memory)
            info["image"] = isinstance(messages[-1]["content"], list)
            result = self.backend.complete(
                messages, response_format=self._response_format, deadline_s=self.deadline_s
            )
            info.update(
                retries=result.retries,
                prompt_tokens=result.prompt_tokens,
                completion_tokens=result.completion_tokens,
                llm_latency_s=result.latency_s,
                finish_reason=result.finish_reason,
                response_format=result.response_format_used,
                replayed=result.replayed,
            )
            reply = parse_reply(result.content, self.commands)
        except ReplayMissError:
            raise
        except ChatError as err:
            info["retries"] = err.retries
            return self._fallback(err.kind, str(err), info, start)
        except ReplyError as err:
            return self._fallback(err.kind, str(err), info, start)
        except Exception as err:  # a bug must not stop the car either; it is logged in full
            log.exception("LVLM planner failed unexpectedly")
            return self._fallback("internal", f"{type(err).__name__}: {err}", info, start)
        self._previous, self._current = self._current, reply.command
        self._memory.append(MemoryEntry(float(observation.time), reply.command, reply.reasoning))
        info["latency_s"] = time.monotonic() - start
        self.stats.add(info)
        return Decision(reply.command, reply.reasoning, False, info)

    def _fallback(self, kind: str, reason: str, info: dict[str, Any], start: float) -> Decision:
        info.update(failure=kind, reason=reason, latency_s=time.monotonic() - start)
        self.stats.add(info)
        log.warning(
            "LVLM planner fallback at t=%.2f s (%s): %s; keeping %s",
            info["time"],
            kind,
            reason,
            self._current.value,
        )
        rationale = f"fallback ({kind}): {reason}; keeping the current task {self._current.value}"
        return Decision(self._current, rationale, True, info)
