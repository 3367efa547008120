"""What enters an episode's key besides its seed: the planner's, the builder's and the
scenario's settings, resolved from a condition and a method
(:func:`~benchmarks.experiment.conditions.episode_specs` puts them in the spec).

An option enters a key only when it is set, so that the rows run before it existed keep
their keys and are still found by a resumed run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from benchmarks.experiment.planner_choice import PlannerChoice

# The functions take a benchmarks.experiment.conditions.Condition; that module imports this
# one, so the type is not imported here.
Condition = Any

__all__ = [
    "builder_identity",
    "local_settings",
    "planner_identity",
    "resolve_acc",
    "resolve_options",
    "resolve_recklessness",
    "scenario_identity",
]


def resolve_recklessness(condition: Condition) -> float:
    """The offline planner's recklessness under ``condition``."""
    if condition.recklessness is not None:
        return float(condition.recklessness)
    from planner.hurried import DEFAULT_RECKLESSNESS

    return float(DEFAULT_RECKLESSNESS[condition.safety_instruction])


def resolve_acc(condition: Condition) -> tuple[float, bool]:
    """The ACC's ``(leader_decel, engage_at_safe_distance)`` under ``condition``: its own
    values, or the builder's defaults for its ``literal`` setting where it leaves them None."""
    from mpcbuilder.driving.envs.highway_setup import acc_leader

    return acc_leader(condition.literal, condition.leader_decel, condition.engage_at_safe_distance)


def resolve_options(condition: Condition) -> tuple[float, bool, bool]:
    """The iOCP margin, the turned bodies and IDLE continuing a lane change under
    ``condition``: its own values, or the builder's defaults (for its ``literal`` setting)
    where it leaves them None."""
    from mpcbuilder.driving.envs.highway_setup import (
        HIGHWAY_IDLE_CONTINUES,
        iocp_margin_for,
        turned_bodies_for,
    )

    literal = condition.literal
    idle = condition.idle_continues
    return (
        iocp_margin_for(literal, condition.iocp_margin),
        turned_bodies_for(literal, condition.turned_bodies),
        HIGHWAY_IDLE_CONTINUES if idle is None else bool(idle),
    )


def planner_identity(choice: PlannerChoice, condition: Condition, method: str) -> dict[str, Any]:
    """The planner's settings that decide what it answers (the key's planner part)."""
    pid = method == "pid"
    if choice.kind == "offline":
        # The emulation's only prompt-dependent setting is its recklessness; the safety
        # instruction is resolved into it, so equal behaviour gives equal keys.
        return {
            "kind": "offline",
            "recklessness": resolve_recklessness(condition),
            "speed_commands": pid,
        }
    if condition.recklessness is not None:
        raise ValueError(
            f"condition {condition.name!r} sets the offline planner's recklessness; "
            f"it cannot be run with the {choice.kind!r} planner"
        )
    out = {
        "kind": choice.kind,
        "model": choice.model,
        "safety_instruction": condition.safety_instruction,
        "vision": choice.vision,
        "commands": "pid" if pid else "mpc",
    }
    if choice.kind == "openai":
        out["base_url"] = choice.base_url
    elif choice.kind == "local":
        from planner.local import LOCAL_SAMPLING

        out["vision"] = False  # no packaged model sees images
        out["gguf"] = Path(choice.gguf).name if choice.gguf else None
        out["sampling"] = dict(LOCAL_SAMPLING)
    else:
        out["recording_dir"] = str(choice.recording_dir)
    return out


def builder_identity(
    condition: Condition, method: str, num_samples: int, trig: str = "xla"
) -> dict[str, Any] | None:
    """The MPC builder's settings (None for the PID baseline); ``trig`` is the ego
    bicycle's sin/cos (:class:`~mpcbuilder.primitives.KinematicBicycle`)."""
    if method == "pid":
        return None
    literal = condition.literal
    margin, turned, idle = resolve_options(condition)
    out: dict[str, Any] = {
        "use_switcher": method == "mpcbuilder",
        "num_samples": int(num_samples),
        "literal": literal if isinstance(literal, bool) else sorted(literal),
    }
    if method == "mpcbuilder":
        # Without the switcher the iOCP limit is never read: leaving it out lets a
        # direct-solve episode be shared by conditions that differ only in n_max.
        out["n_max"] = int(condition.n_max)
        if condition.feasibility_menu:  # only when on: the paper's keys stay as they were
            out["menu"] = True
        out["lesser_evil"] = bool(condition.lesser_evil)
        if condition.self_iocp is not True:  # only when not the default: keys stay
            out["self_iocp"] = condition.self_iocp
        if condition.abort_solves_keep:  # only when on, like the options below
            out["abort_solves_keep"] = True
        if condition.abort_only_for_target_lane:
            out["abort_only_for_target_lane"] = True
        if margin:  # only when set, like the options below
            out["iocp_margin"] = margin
    if idle:  # both methods request their tasks through the builder's rules
        out["idle_continues"] = True
    # Only when set: the keys of the rows run before these options stay as they were (an
    # absent leader_decel is the paper's constant-speed leader).
    leader_decel, engage = resolve_acc(condition)
    if leader_decel:
        out["leader_decel"] = leader_decel
    if engage:
        out["engage_at_safe_distance"] = True
    if condition.predict_leader_braking:
        out["predict_leader_braking"] = True
    if condition.min_ess:
        out["min_ess"] = float(condition.min_ess)
    if condition.mppi_iterations != 1:
        out["mppi_iterations"] = int(condition.mppi_iterations)
    if turned:
        out["turned_bodies"] = True
    if condition.task_lane_leader:
        out["task_lane_leader"] = True
    if trig != "xla":
        out["trig"] = trig
    return out


def scenario_identity(condition: Condition, method: str) -> dict[str, Any] | None:
    """The scenario's departures from the paper's (None: the paper's scenario).

    LVLM2PID's ego (an ``MDPVehicle``) has its own target speed, which the NPCs already
    see: ``ego_target_speed`` changes nothing there, so its episodes are the paper's.
    """
    if condition.ego_target_speed is None or method == "pid":
        return None
    return {"ego_target_speed": float(condition.ego_target_speed)}


def local_settings(choice: PlannerChoice) -> dict[str, Any] | None:
    """The local model's server settings (None for another planner)."""
    if choice.kind != "local":
        return None
    return {"gguf": choice.gguf, "threads": choice.llm_threads, "n_ctx": choice.llm_ctx}
