"""The LVLM task planner (paper Section IV-B): prompt, ask, parse; never stop the car.

Every fault (the deadline passing, HTTP errors once retries are spent, an empty, malformed,
ambiguous, truncated or hostile reply, a command outside the command set) gives a fallback
decision: the current task, ``fallback=True``, the reason in ``rationale``; it is logged
and counted. The MPC keeps executing its current task meanwhile (Section IV-A), so a
control loop must treat a fallback decision as "no new command", not re-issue it.

A server that cannot take images (llama.cpp without a multimodal projector) is not a
fault for long: the planner goes text-only for the rest of the run and re-sends the
decision without the image, within the same deadline.
"""

from __future__ import annotations

import collections
import copy
import logging
import re
import time
from collections.abc import Sequence
from typing import Any

from mpcbuilder.driving.commands import Command
from mpcbuilder.driving.feedback import Feedback, SwitchStatus
from mpcbuilder.driving.menu import MenuEntry
from mpcbuilder.driving.scene import Observation
from planner.accounting import EpisodeStats
from planner.base import Decision
from planner.client import ChatBackend, ChatError, ChatResult, ReplayMissError
from planner.parse import (
    PROSE_SOURCES,
    ReplyError,
    StructuredOutput,
    parse_reply,
    response_format,
)
from planner.prompt import MemoryEntry, PromptBuilder

log = logging.getLogger(__name__)

# What an "unsupported" error says when it is the image the server cannot take.
_IMAGE_WORDS = re.compile(r"image|vision|multi-?modal|mmproj", re.IGNORECASE)


def _image_unsupported(err: ChatError) -> bool:
    return err.kind == "unsupported" and _IMAGE_WORDS.search(str(err)) is not None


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

    Attributes:
      text_only: True once the server refused an image (``"unsupported"``); from then on,
        across episodes, prompts carry no image. Set it to False to try images again.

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
        self.text_only = False
        self._text_prompt: PromptBuilder | None = None
        self._prose_noted = False

    def __enter__(self) -> LVLMPlanner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the backend (its connection) when it has ``close``; idempotent."""
        close = getattr(self.backend, "close", None)
        if close is not None:
            close()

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
        """The episode's accounting (see :class:`planner.accounting.EpisodeStats`), the
        model and whether the planner is :attr:`text_only`."""
        return {
            "model": self.backend.params.get("model"),
            **self.stats.summary(),
            "text_only": self.text_only,
        }

    def _note_feedback(self, feedback: Feedback | None) -> None:
        # A rejected command was never executed: MPC Builder went back to the previous task.
        if (
            feedback is not None
            and feedback.status is SwitchStatus.REJECTED
            and feedback.command is self._current
        ):
            self._current = self._previous

    def plan(
        self,
        observation: Observation,
        feedback: Feedback | None,
        menu: Sequence[MenuEntry] | None = None,
    ) -> Decision:
        """Ask the model for the next task command.

        Args:
          observation: the current scene (its image is sent in vision mode).
          feedback: MPC Builder's feedback about the last command, or None.
          menu: MPC Builder's feasibility menu for this decision (opt-in, beyond the
            paper: :meth:`mpcbuilder.driving.MPCBuilder.feasibility_menu`), shown in the prompt.

        Returns:
          The decision; ``info`` holds ``latency_s``, ``llm_latency_s``, ``retries``,
          ``prompt_tokens``, ``completion_tokens``, ``image`` (whether the answered request
          carried one), ``finish_reason``, ``response_format``, ``reply_source`` (see
          :class:`planner.parse.Reply`), ``prose_reply`` (read from prose although
          ``response_format`` was sent), ``image_unsupported`` (True on the decision that
          switched to text-only), ``failure`` (None or its kind; ``"truncated"``: cut off
          by the token limit before a command) and ``reason`` on failure.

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
            result = self._ask(observation, feedback, info, start, menu)
            info.update(
                retries=info["retries"] + result.retries,
                prompt_tokens=result.prompt_tokens,
                completion_tokens=result.completion_tokens,
                cached_tokens=result.cached_tokens,
                llm_latency_s=result.latency_s,
                finish_reason=result.finish_reason,
                response_format=result.response_format_used,
                replayed=result.replayed,
            )
            try:
                reply = parse_reply(result.content, self.commands)
            except ReplyError as err:
                if result.finish_reason != "length":
                    raise
                # Not the model's format: the token limit cut the reply before the command.
                raise ReplyError(
                    "truncated",
                    f"reply cut off by the token limit after {result.completion_tokens} "
                    f"tokens ({err})",
                ) from None
        except ReplayMissError:
            raise
        except ChatError as err:
            info["retries"] += err.retries
            return self._fallback(err.kind, str(err), info, start)
        except ReplyError as err:
            return self._fallback(err.kind, str(err), info, start)
        except Exception as err:  # a bug must not stop the car either; it is logged in full
            log.exception("LVLM planner failed unexpectedly")
            return self._fallback("internal", f"{type(err).__name__}: {err}", info, start)
        info["reply_source"] = reply.source
        info["prose_reply"] = result.response_format_used and reply.source in PROSE_SOURCES
        if info["prose_reply"] and not self._prose_noted:
            self._prose_noted = True
            log.info("the server answered prose although asked for JSON (response_format)")
        self._previous, self._current = self._current, reply.command
        self._memory.append(MemoryEntry(float(observation.time), reply.command, reply.reasoning))
        info["latency_s"] = time.monotonic() - start
        self.stats.add(info)
        return Decision(reply.command, reply.reasoning, False, info)

    def _build(
        self,
        observation: Observation,
        feedback: Feedback | None,
        menu: Sequence[MenuEntry] | None = None,
    ) -> list[dict]:
        prompt = self.prompt
        if self.text_only:
            if self._text_prompt is None:
                # A copy, so that a prompt builder shared with other planners is untouched.
                self._text_prompt = copy.copy(self.prompt)
                self._text_prompt.vision = False
            prompt = self._text_prompt
        return prompt.build(observation, feedback, self._memory, menu)

    def _ask(
        self,
        observation: Observation,
        feedback: Feedback | None,
        info: dict[str, Any],
        start: float,
        menu: Sequence[MenuEntry] | None = None,
    ) -> ChatResult:
        """Send the decision's request; if the server cannot take images, once more
        without the image, at once and within the same deadline."""
        messages = self._build(observation, feedback, menu)
        info["image"] = isinstance(messages[-1]["content"], list)
        try:
            return self.backend.complete(
                messages, response_format=self._response_format, deadline_s=self.deadline_s
            )
        except ChatError as err:
            if not (info["image"] and _image_unsupported(err)):
                raise
            info["retries"] += err.retries
            self.text_only = True
            log.warning(
                "model %r cannot take images (%s); planning text-only from now on",
                self.backend.params.get("model"),
                err,
            )
        info.update(image=False, image_unsupported=True)
        return self.backend.complete(
            self._build(observation, feedback, menu),
            response_format=self._response_format,
            deadline_s=self._remaining(start),
        )

    def _remaining(self, start: float) -> float | None:
        """What is left of this decision's deadline (None: the backend's own default)."""
        total = self.deadline_s
        if total is None:
            total = getattr(self.backend, "deadline_s", None)
        if total is None:
            return None
        return max(1e-3, total - (time.monotonic() - start))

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
