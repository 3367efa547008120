"""What an :class:`~benchmarks.experiment.conditions.EpisodeSpec` becomes in a worker: the
scenario, the builder, the planner and the loop settings it names.

Each factory imports what it builds on first use, so that specs can be made, hashed and
sent to workers without highway-env, JAX or an LLM client being imported.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from benchmarks.experiment.conditions import (
    CONTROL_STEPS_PER_PLAN,
    PID_PLAN_PERIOD,
    PID_RECORD_FREQUENCY,
    EpisodeSpec,
    digest,
)


def scenario_key(spec: EpisodeSpec) -> tuple[Any, ...]:
    """Which adapter the episode needs: ``(discrete, render, scenario departures)``."""
    render = spec.planner["kind"] != "offline" and bool(spec.planner.get("vision"))
    return spec.method == "pid", render, tuple(sorted((spec.scenario or {}).items()))


def make_adapter(spec: EpisodeSpec) -> Any:
    """The highway scenario for ``spec`` (paper defaults; PID: meta-actions at 20 Hz)."""
    from mpcbuilder.driving.envs.highway import HighwayAdapter, HighwayConfig

    discrete, render, _ = scenario_key(spec)
    extra = dict(spec.scenario or {})
    if discrete:
        config = HighwayConfig(
            discrete=True, discrete_frequency=PID_RECORD_FREQUENCY, render=render, **extra
        )
    else:
        config = HighwayConfig(render=render, **extra)
    return HighwayAdapter(config)


def builder_key(spec: EpisodeSpec) -> str | None:
    """Builders with equal keys are interchangeable (a worker keeps one per key)."""
    return None if spec.builder is None else digest(spec.builder)


def make_builder(spec: EpisodeSpec) -> Any:
    """The MPC builder for ``spec`` (None for ``pid``)."""
    if spec.builder is None:
        return None
    from mpcbuilder.driving.envs.highway_setup import highway_builder

    b = spec.builder
    return highway_builder(
        num_samples=b["num_samples"],
        literal=b["literal"],  # True/False, or the list of parts reverted
        use_switcher=b["use_switcher"],
        n_max=b.get("n_max", 50),  # rows from before n_max was in the key ran with 50
        lesser_evil=b.get("lesser_evil", False),  # rows from before the rule ran without it
        self_iocp=b.get("self_iocp", True),
        leader_decel=b.get("leader_decel", 0.0),
        engage_at_safe_distance=b.get("engage_at_safe_distance", False),
        predict_leader_braking=b.get("predict_leader_braking", False),
        min_ess=b.get("min_ess", 0.0),
        mppi_iterations=b.get("mppi_iterations", 1),
        turned_bodies=b.get("turned_bodies", False),
        task_lane_leader=b.get("task_lane_leader", False),
        abort_solves_keep=b.get("abort_solves_keep", False),
        abort_only_for_target_lane=b.get("abort_only_for_target_lane", False),
        iocp_margin=b.get("iocp_margin", 0.0),  # absent: the paper's penalty on g_B
        idle_continues=b.get("idle_continues", False),  # absent: IDLE keeps the lane
        trig=b.get("trig", "xla"),
    )


def make_planner(spec: EpisodeSpec) -> Any:
    """The planner for ``spec`` (a fresh one per episode: planners keep episode memory)."""
    p = spec.planner
    if p["kind"] == "offline":
        from planner.hurried import HurriedDriverPlanner

        return HurriedDriverPlanner(
            recklessness=p["recklessness"], speed_commands=p["speed_commands"]
        )
    from mpcbuilder.driving.commands import MPC_COMMANDS, PID_COMMANDS
    from planner.factory import make_planner as factory

    prompt = {
        "safety": p["safety_instruction"],
        "vision": p["vision"],
        "commands": PID_COMMANDS if p["commands"] == "pid" else MPC_COMMANDS,
    }
    record = None
    if spec.record_dir and p["kind"] in ("openai", "local"):
        Path(spec.record_dir).mkdir(parents=True, exist_ok=True)
        record = Path(spec.record_dir) / f"{spec.recording_stem}.jsonl"
    if p["kind"] == "local":
        local = spec.local or {}
        return factory(
            "local",
            model=p["model"],
            gguf=local.get("gguf"),
            threads=local.get("threads"),
            n_ctx=local.get("n_ctx", 4096),
            record=record,
            **p["sampling"],
            **prompt,
        )
    if p["kind"] == "openai":
        return factory(
            "openai",
            base_url=p["base_url"],
            model=p["model"],
            api_key_env=spec.api_key_env,
            record=record,
            **prompt,
        )
    recording = Path(p["recording_dir"]) / f"{spec.recording_stem}.jsonl"
    return factory("replay", recording=recording, model=p["model"], **prompt)


def make_loop_config(spec: EpisodeSpec) -> Any:
    """The loop settings (paper: 30 control steps per plan, PID planning at 1 Hz)."""
    from mpcbuilder.driving.envs.episode import LoopConfig

    return LoopConfig(
        method=spec.method,
        control_steps_per_plan=CONTROL_STEPS_PER_PLAN,
        pid_plan_period=PID_PLAN_PERIOD,
        max_steps=spec.max_steps,
        image_for_planner=scenario_key(spec)[1],
        feasibility_menu=bool((spec.builder or {}).get("menu", False)),
    )


def run_spec_episode(
    spec: EpisodeSpec, builder: Any = None, on_step: Any = None, adapter: Any = None
) -> Any:
    """One episode of ``spec`` in this process with fresh pieces (no worker caching): for
    measurement tools that watch an episode (``on_step``) or swap its builder.

    Args:
      spec: the episode.
      builder: the MPC builder to use instead of :func:`make_builder`'s.
      on_step: passed to :func:`~mpcbuilder.driving.envs.episode.run_episode`.
      adapter: the scenario to use instead of a fresh :func:`make_adapter` one.

    Returns:
      ``(log, adapter)``: the episode's log and the adapter it ran in (still open).
    """
    from mpcbuilder.driving.envs.episode import run_episode

    adapter = make_adapter(spec) if adapter is None else adapter
    planner = make_planner(spec)
    try:
        log = run_episode(
            adapter,
            planner,
            make_builder(spec) if builder is None else builder,
            make_loop_config(spec),
            spec.seed,
            on_step=on_step,
        )
    finally:
        close = getattr(planner, "close", None)
        if close is not None:
            close()
    return log, adapter
