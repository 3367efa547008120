"""The LVLM prompt of the paper's Fig. 3, rendered from plain, editable template files.

The sections are the paper's: the user instruction, the sensor observation as text, a
note on the attached bird's-eye-view image, the in-context memory of the last decisions,
MPC Builder's feasibility feedback, the safety instructions (switchable, for the paper's
ablation), the command format and the zero-shot chain-of-thought cue. They are laid out
so that a server's prompt cache can reuse most of each request: what does not change
between decisions (the planner's role, the instruction, the image note, the safety
instructions, the commands and format, the cue) is the system message, in the order of
``templates/prefix.txt``; the user message (``templates/user.txt``) holds the memory,
the feedback and, last, the observation. The image travels as a base64 PNG ``image_url``
part; in text-only mode, or when the observation has no image, the user content is a
plain string.

Templates use :class:`string.Template` (``$name``), so the JSON example in ``format.txt``
needs no escaping. A user directory overrides the packaged templates file by file.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
import re
import string
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mpcbuilder.driving.commands import MPC_COMMANDS, Command
from mpcbuilder.driving.feedback import Feedback
from mpcbuilder.driving.scene import VEHICLE_LENGTH, Observation
from planner.png import png_data_url

#: The user instruction of the paper's experiments (Section V-A).
PAPER_INSTRUCTION = (
    "You should now act as a mature driving assistant who can give accurate and correct "
    "advice for a human driver in complex highway driving scenarios. The passengers say, "
    '"I\'m in a hurry."'
)
#: d_safe^acc of the paper's Table I [m], centre to centre.
D_SAFE = 10.0


@dataclasses.dataclass(frozen=True)
class Templates:
    """The prompt's text templates, one per file name stem (``"system"``, ``"safety"``, ...).

    Attributes:
      texts: template name -> template text.
    """

    texts: Mapping[str, str]

    @classmethod
    def load(cls, directory: str | Path | None = None) -> Templates:
        """Load the packaged templates, overridden by ``directory/*.txt`` when given.

        Example:
          >>> "I'm in a hurry" in Templates.load().texts["instruction"]
          True
        """
        texts = {}
        for entry in importlib.resources.files("planner").joinpath("templates").iterdir():
            if entry.name.endswith(".txt"):
                texts[entry.name[:-4]] = entry.read_text(encoding="utf-8")
        if directory is not None:
            directory = Path(directory)
            if not directory.is_dir():
                raise FileNotFoundError(f"template directory {directory} does not exist")
            for path in sorted(directory.glob("*.txt")):
                texts[path.stem] = path.read_text(encoding="utf-8")
        return cls(texts)

    def render(self, name: str, **values: Any) -> str:
        """Fill template ``name``; a missing ``$value`` raises KeyError naming it."""
        try:
            text = self.texts[name]
        except KeyError:
            raise KeyError(f"no template {name!r}; have {sorted(self.texts)}") from None
        return string.Template(text).substitute(values).strip("\n")


@dataclasses.dataclass(frozen=True)
class MemoryEntry:
    """One past decision kept as in-context memory."""

    time: float
    command: Command
    reasoning: str


def _lane_relation(offset: int) -> str:
    if offset == 0:
        return "your lane"
    side = "left" if offset < 0 else "right"
    n = abs(offset)
    return f"the lane to your {side}" if n == 1 else f"{n} lanes to your {side}"


def _speed_relation(dv: float) -> str:
    if dv > 0.05:
        return "faster than you"
    if dv < -0.05:
        return "slower than you"
    return "relative to you"


def one_line(text: str, limit: int) -> str:
    """Collapse whitespace and truncate, so quoted model text cannot open new prompt
    sections or grow the prompt without bound."""
    text = re.sub(r"\s+", " ", text).strip()
    return text if len(text) <= limit else text[: limit - 1].rstrip() + "…"


class PromptBuilder:
    """Builds the chat messages for one planning step.

    Args:
      instruction: the user instruction; default the paper's "I'm in a hurry" one.
      safety: include the safety instructions (on by default; off for the ablation).
      d_safe: the centre-to-centre safe distance the safety instructions ask for [m].
      vision: attach the bird's-eye-view image when the observation has one.
      chain_of_thought: include the zero-shot chain-of-thought cue.
      commands: the commands the planner may answer.
      max_vehicles: at most this many nearby vehicles are described, nearest first.
      range_m: only vehicles within this longitudinal distance are described [m].
      memory_chars: each remembered reasoning is cut to this many characters.
      templates: a :class:`Templates`, or a directory overriding the packaged ones.

    Example:
      >>> import numpy as np
      >>> obs = Observation(0.0, [0, 4, 0, 25], np.zeros((0, 4)), [0, 4, 8])
      >>> messages = PromptBuilder(vision=False).build(obs)
      >>> [m["role"] for m in messages]
      ['system', 'user']
    """

    def __init__(
        self,
        *,
        instruction: str | None = None,
        safety: bool = True,
        d_safe: float = D_SAFE,
        vision: bool = True,
        chain_of_thought: bool = True,
        commands: Sequence[Command] = MPC_COMMANDS,
        max_vehicles: int = 8,
        range_m: float = 120.0,
        memory_chars: int = 300,
        templates: Templates | str | Path | None = None,
    ) -> None:
        self.templates = (
            templates if isinstance(templates, Templates) else Templates.load(templates)
        )
        self.instruction = (
            instruction if instruction is not None else self.templates.render("instruction")
        )
        self.safety = safety
        self.d_safe = float(d_safe)
        self.vision = vision
        self.chain_of_thought = chain_of_thought
        self.commands = tuple(commands)
        self.max_vehicles = max_vehicles
        self.range_m = range_m
        self.memory_chars = memory_chars
        self._descriptions = self._command_descriptions()

    def _command_descriptions(self) -> dict[Command, str]:
        out = {}
        for line in self.templates.texts.get("commands", "").splitlines():
            name, sep, text = line.partition(":")
            if sep:
                try:
                    out[Command.parse(name)] = text.strip()
                except ValueError:
                    continue
        return out

    # -- sections ---------------------------------------------------------------------

    def observation_text(self, obs: Observation) -> str:
        """The sensor observation as text: lanes, ego lane and speed, nearby vehicles."""
        ego_x, _, theta, v = obs.ego
        ego_vx = v * math.cos(theta)
        lane, n = obs.ego_lane, obs.n_lanes
        if n == 1:
            position = "the only lane"
        elif lane == 0:
            position = "the leftmost lane"
        elif lane == n - 1:
            position = "the rightmost lane"
        else:
            position = "a middle lane"
        left = f"lane {lane - 1} is to your left" if lane > 0 else "there is no lane to your left"
        right = (
            f"lane {lane + 1} is to your right"
            if lane < n - 1
            else "there is no lane to your right"
        )
        lines = []
        veh = obs.vehicles
        if len(veh):
            dx = veh[:, 0] - ego_x
            near = np.flatnonzero(np.abs(dx) <= self.range_m)
            # Stable sort: equal distances keep the observation's order (deterministic).
            near = near[np.argsort(np.abs(dx[near]), kind="stable")][: self.max_vehicles]
            for i, j in enumerate(near, start=1):
                x, y, vx, _ = veh[j]
                lane_j = int(obs.lane_of(y))
                dv = vx - ego_vx
                lines.append(
                    self.templates.render(
                        "vehicle",
                        index=i,
                        lane=lane_j,
                        lane_relation=_lane_relation(lane_j - lane),
                        distance=f"{abs(dx[j]):.1f}",
                        position="ahead" if dx[j] > 0 else "behind",
                        relative_speed=f"{abs(dv):.1f}",
                        speed_relation=_speed_relation(dv),
                        speed=f"{vx:.1f}",
                    )
                )
        vehicles = "\n".join(lines) or self.templates.render(
            "no_vehicles", range=f"{self.range_m:g}"
        )
        return self.templates.render(
            "observation",
            time=f"{obs.time:.1f}",
            n_lanes=n,
            last_lane=n - 1,
            ego_lane=lane,
            ego_lane_position=position,
            left_lane=left,
            right_lane=right,
            speed=f"{v:.1f}",
            speed_kmh=f"{v * 3.6:.0f}",
            n_vehicles=len(lines),
            vehicle_length=f"{VEHICLE_LENGTH:g}",
            vehicles=vehicles,
        )

    def memory_text(self, memory: Iterable[MemoryEntry]) -> str:
        entries = [
            self.templates.render(
                "memory_entry",
                time=f"{m.time:.1f}",
                command=m.command.value,
                reasoning=one_line(m.reasoning, self.memory_chars).replace('"', "'"),
            )
            for m in memory
        ]
        return self.templates.render("memory", entries="\n".join(entries)) if entries else ""

    def feedback_text(self, feedback: Feedback | None) -> str:
        if feedback is None:
            return ""
        return self.templates.render("feedback", feedback=feedback.describe())

    def menu_text(self, menu: Sequence[Any] | None) -> str:
        """The feasibility menu (:meth:`mpcbuilder.driving.MPCBuilder.feasibility_menu`), one
        line per command of this planner's command set; "" without one."""
        if not menu:
            return ""
        entries = "\n".join(f"- {e.describe()}" for e in menu if e.command in self.commands)
        return self.templates.render("menu", entries=entries) if entries else ""

    def safety_text(self) -> str:
        if not self.safety:
            return ""
        return self.templates.render(
            "safety", d_safe=f"{self.d_safe:g}", gap=f"{self.d_safe - VEHICLE_LENGTH:g}"
        )

    def format_text(self) -> str:
        names = [c.value for c in self.commands]
        listed = ", ".join(names[:-1]) + " or " + names[-1] if len(names) > 1 else names[0]
        command_list = "\n".join(
            f"- {c.value}: {self._descriptions[c]}" if c in self._descriptions else f"- {c.value}"
            for c in self.commands
        )
        return self.templates.render("format", commands=listed, command_list=command_list)

    # -- messages ---------------------------------------------------------------------

    def _sections(
        self,
        observation: Observation,
        feedback: Feedback | None,
        memory: Iterable[MemoryEntry],
        with_image: bool,
        menu: Sequence[Any] | None = None,
    ) -> dict[str, str]:
        # Every section is offered to both layout templates, so a user's copy of
        # prefix.txt / user.txt can move any section from one message to the other.
        return {
            "system": self.templates.render("system"),
            "instruction": self.instruction.strip(),
            "observation": self.observation_text(observation),
            "image": self.templates.render("image") if with_image else "",
            "memory": self.memory_text(memory),
            "feedback": self.feedback_text(feedback),
            "menu": self.menu_text(menu),
            "safety": self.safety_text(),
            "format": self.format_text(),
            "cot": self.templates.render("cot") if self.chain_of_thought else "",
        }

    def _layout(self, name: str, sections: Mapping[str, str]) -> str:
        text = self.templates.render(name, **sections)
        return re.sub(r"\n{3,}", "\n\n", text).strip() + "\n"

    def system_text(self, *, with_image: bool = False) -> str:
        """The system message: what does not change between decisions (``prefix.txt``).

        It is a stable prefix of every request of a run, so a server with a prompt cache
        (llama.cpp, vLLM, OpenAI) reads it once instead of at every decision.
        """
        empty = Observation(0.0, [0.0, 0.0, 0.0, 0.0], np.zeros((0, 4)), [0.0])
        return self._layout("prefix", self._sections(empty, None, (), with_image))

    def user_text(
        self,
        observation: Observation,
        feedback: Feedback | None = None,
        memory: Iterable[MemoryEntry] = (),
        *,
        with_image: bool = False,
    ) -> str:
        """The user message (``user.txt``): memory, feedback, then the observation last;
        empty sections dropped."""
        return self._layout("user", self._sections(observation, feedback, memory, with_image))

    def build(
        self,
        observation: Observation,
        feedback: Feedback | None = None,
        memory: Iterable[MemoryEntry] = (),
        menu: Sequence[Any] | None = None,
    ) -> list[dict[str, Any]]:
        """The chat-completions ``messages`` for one planning step.

        Args:
          observation: the current scene.
          feedback: MPC Builder's feedback about the last command, or None.
          memory: past decisions, oldest first.
          menu: MPC Builder's feasibility menu (opt-in), or None.

        Returns:
          ``[system, user]`` messages. The system message holds what stays the same
          between decisions (role, instruction, safety, commands, format); the user
          message holds memory, feedback and, last, the observation. The user content
          is a list of a text part and an ``image_url`` part when an image is
          attached, else a string.
        """
        with_image = self.vision and observation.image is not None
        sections = self._sections(observation, feedback, memory, with_image, menu)
        text = self._layout("user", sections)
        system = {"role": "system", "content": self._layout("prefix", sections)}
        if not with_image:
            return [system, {"role": "user", "content": text}]
        image = {"type": "image_url", "image_url": {"url": png_data_url(observation.image)}}
        return [system, {"role": "user", "content": [{"type": "text", "text": text}, image]}]
