"""Method × condition → one fully resolved episode, and how to build its pieces.

The experiment is a grid of **methods** (the paper's Section V-B) and **conditions** (the
main setting and its ablations):

=============  ====================================================================
method         what runs
=============  ====================================================================
mpcbuilder     LVLM-MPCBuilder: feasibility check, iOCP (n_max = 100), rejection,
               feedback to the planner
direct         LVLM2MPC: the same composed target OCP solved directly, no feedback
pid            LVLM2PID: highway-env's ``DiscreteMetaAction`` controller, a plan every
               1 s, commands incl. FASTER / SLOWER, no feedback
=============  ====================================================================

A condition says what changes (the prompt's safety instruction, the iOCP, the planner's
recklessness, Table I's literal costs); the named ones are
:mod:`benchmarks.experiment.named_conditions`, re-exported here. :func:`episode_specs`
crosses both with the seeds into :class:`EpisodeSpec` values. A spec holds the *resolved*
settings (the planner's recklessness, not "default"), and its :attr:`EpisodeSpec.key` is
a hash of exactly those: two conditions that resolve to the same episode (the sweep's
default point and the main condition, for the offline planner) share one key, so the
episode runs once and both read it. The key is also what the JSONL resume matches on, so
a row is never attributed to a setting it was not run with.

What a spec becomes in a worker (scenario, builder, planner, loop settings) is
:mod:`benchmarks.experiment.factories`. Nothing heavy (JAX, highway-env) is imported here:
this module is imported by the parent process and by every spawned worker before the
worker has set its XLA flags.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Iterable, Sequence
from typing import Any

from benchmarks.experiment.condition import (  # noqa: F401 (METHOD_NAMES: re-exported)
    METHOD_NAMES,
    METHODS,
    Condition,
)
from benchmarks.experiment.identity import (
    builder_identity,
    local_settings,
    planner_identity,
    scenario_identity,
)
from benchmarks.experiment.named_conditions import (  # noqa: F401 (re-exported)
    CONDITIONS,
    MAIN,
    PREVIOUS_OPTIONS,
    literal_part_condition,
    sweep_condition,
)
from benchmarks.experiment.planner_choice import PlannerChoice

#: Bump when the protocol changes in a way the spec does not capture, so that old JSONL
#: rows stop matching (resume would otherwise mix them with new ones).
PROTOCOL_VERSION = 1

#: Control steps the MPC runs after the iOCP steps of one plan (paper Section V-B).
CONTROL_STEPS_PER_PLAN = 30
#: Planning period of LVLM2PID [s] (paper: 1 Hz).
PID_PLAN_PERIOD = 1.0
#: Frequency at which the PID episode is *recorded* [Hz]: the meta-action is sent at the
#: 1 Hz planning steps and IDLE in between, so its trajectory has the same 20 Hz
#: resolution as the MPC ones and the lane-change and gap metrics see the same samples.
PID_RECORD_FREQUENCY = 20


@dataclasses.dataclass(frozen=True)
class EpisodeSpec:
    """One episode, fully resolved. Plain data: it is pickled to the workers.

    Attributes:
      condition: the condition that asked for it (a label; the key does not include it).
      method: ``"mpcbuilder"``, ``"direct"`` or ``"pid"``.
      seed: the episode seed.
      max_steps: control steps (None: the scenario's full 50 s = 1000 steps).
      planner: the planner's resolved identity (JSON-ready).
      builder: the MPC builder's settings (JSON-ready), None for ``pid``.
      record_dir: where an ``openai`` or ``local`` planner records (not part of the key).
      api_key_env: the env var holding the API key (not part of the key).
      local: ``local``: the server's speed settings (``gguf``, ``threads``, ``n_ctx``;
        the key has the model's name and file name instead).
      scenario: ``HighwayConfig`` fields that differ from the paper's scenario (None: none).
      engine: ``"highway-env"`` (the highway-env loop) or ``"jax"`` (the in-graph loop,
        :mod:`mpcbuilder.driving.closed_loop`; in the key only when not the default, so
        the rows of the highway-env loop keep their keys).
    """

    condition: str
    method: str
    seed: int
    max_steps: int | None
    planner: dict[str, Any]
    builder: dict[str, Any] | None
    record_dir: str | None = None
    api_key_env: str = "OPENAI_API_KEY"
    local: dict[str, Any] | None = None
    scenario: dict[str, Any] | None = None
    engine: str = "highway-env"

    def identity(self) -> dict[str, Any]:
        """Everything that determines the episode's outcome."""
        out = {
            "protocol": PROTOCOL_VERSION,
            "method": self.method,
            "seed": self.seed,
            "max_steps": self.max_steps,
            "planner": self.planner,
            "builder": self.builder,
            "loop": {
                "control_steps_per_plan": CONTROL_STEPS_PER_PLAN,
                "pid_plan_period": PID_PLAN_PERIOD,
                "pid_record_frequency": PID_RECORD_FREQUENCY,
            },
        }
        if self.scenario:  # only when set: the paper scenario's keys stay as they were
            out["scenario"] = self.scenario
        if self.engine != "highway-env":
            out["engine"] = self.engine
        return out

    @property
    def key(self) -> str:
        """A stable hash of :meth:`identity` (the resume key)."""
        return digest(self.identity())

    @property
    def recording_stem(self) -> str:
        """File stem of the episode's LVLM recording: the same for the ``openai`` or
        ``local`` run that records it and the ``replay`` run that reads it (neither the
        kind, the paths nor the local sampling settings enter it)."""
        planner = {
            k: v
            for k, v in self.planner.items()
            if k not in ("kind", "base_url", "recording_dir", "gguf", "sampling")
        }
        tag = digest({"planner": planner, "builder": self.builder, "method": self.method})[:10]
        return f"{self.method}_{self.seed}_{tag}"


def digest(obj: Any) -> str:
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def episode_specs(
    conditions: Iterable[Condition],
    seeds: Sequence[int],
    methods: Sequence[str] = METHODS,
    max_steps: int | None = None,
    planner: PlannerChoice | None = None,
    num_samples: int = 1024,
    trig: str = "xla",
) -> list[EpisodeSpec]:
    """Cross conditions × their methods (restricted to ``methods``) × seeds, with MPPI's
    ``num_samples`` and the ego bicycle's ``trig`` for every MPC method.

    Returns:
      The specs, condition by condition, method by method, seed by seed. Several may share
      a key (see the module docstring).
    """
    choice = planner if planner is not None else PlannerChoice()
    unknown = set(methods) - set(METHODS)
    if unknown:
        raise ValueError(f"unknown methods {sorted(unknown)}; known: {list(METHODS)}")
    specs = []
    for condition in conditions:
        for method in METHODS:
            if method not in methods or method not in condition.methods:
                continue
            ident = planner_identity(choice, condition, method)
            build = builder_identity(condition, method, num_samples, trig)
            for seed in seeds:
                specs.append(
                    EpisodeSpec(
                        condition=condition.name,
                        method=method,
                        seed=int(seed),
                        max_steps=max_steps,
                        planner=ident,
                        builder=build,
                        record_dir=choice.record_dir
                        if choice.kind in ("openai", "local")
                        else None,
                        api_key_env=choice.api_key_env,
                        local=local_settings(choice),
                        scenario=scenario_identity(condition, method),
                    )
                )
    return specs


# -- building the pieces (in the worker) ---------------------------------------------------
