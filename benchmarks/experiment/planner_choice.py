"""Which planner the experiment uses: the offline emulation, an OpenAI-compatible
endpoint, a packaged local model or a recording (:class:`PlannerChoice`)."""

from __future__ import annotations

import dataclasses

#: Planners the experiment can use.
PLANNER_KINDS: tuple[str, ...] = ("offline", "local", "openai", "replay")


@dataclasses.dataclass(frozen=True)
class PlannerChoice:
    """Which planner the experiment uses (the same one for every method).

    Attributes:
      kind: ``"offline"`` (the emulation, :class:`planner.hurried.HurriedDriverPlanner`),
        ``"openai"`` (an OpenAI-compatible endpoint), ``"local"`` (a packaged model on a
        local llama.cpp server, :mod:`planner.local`) or ``"replay"`` (a recording).
      model, base_url, api_key_env: the endpoint (``openai``; ``model`` also for local
        and replay).
      vision: send the bird's-eye-view image (the paper's LVLM saw it; ``local`` never).
      record_dir: ``openai`` and ``local``: record every episode's exchanges to
        ``record_dir/<recording stem>.jsonl`` (a side effect, not part of the episode key).
      recording_dir: ``replay``: where those recordings are.
      gguf: ``local``: a ``.gguf`` file instead of the packaged model.
      llm_threads, llm_ctx: ``local``: server threads (None: one per server core) and
        context size; they change speed, not answers, so they are not in the key.
    """

    kind: str = "offline"
    model: str = "gpt-4o"
    base_url: str = "https://api.openai.com/v1"
    api_key_env: str = "OPENAI_API_KEY"
    vision: bool = True
    record_dir: str | None = None
    recording_dir: str | None = None
    gguf: str | None = None
    llm_threads: int | None = None
    llm_ctx: int = 4096

    def __post_init__(self) -> None:
        if self.kind not in PLANNER_KINDS:
            raise ValueError(f"planner kind must be one of {PLANNER_KINDS}, got {self.kind!r}")
        if self.kind == "replay" and not self.recording_dir:
            raise ValueError("the replay planner needs recording_dir")
