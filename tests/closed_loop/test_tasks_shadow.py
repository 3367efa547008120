"""The in-graph task bookkeeping (``closed_loop.tasks``) against the host MPCBuilder.

A real host episode (highway-env, the host builder, the offline planner) is run, and at
every step the JAX :func:`request` and :func:`advance` are given the same inputs the host
builder had (the command, the observation, the switcher's outcome as the host's switcher
computed it): their tasks, count, feedback, statistics and status must be the host's after
every step. This tests the rules, independently of whether the two engines' MPPI agree.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("highway_env")

from mpcbuilder.driving import SwitchStatus, Task  # noqa: E402
from mpcbuilder.driving.closed_loop import codes  # noqa: E402
from mpcbuilder.driving.closed_loop.tasks import (  # noqa: E402
    Outcome,
    advance,
    continues,
    initial_tasks,
    request,
)
from mpcbuilder.driving.envs import HighwayAdapter, HighwayConfig  # noqa: E402
from mpcbuilder.driving.envs.highway_setup import highway_builder  # noqa: E402
from mpcbuilder.feasibility import check_feasibility  # noqa: E402
from planner.hurried import HurriedDriverPlanner  # noqa: E402

CODE = {c: i for i, c in enumerate(codes.COMMANDS)}
STATUS = {s: i for i, s in enumerate(codes.STATUSES)}

_request = jax.jit(request, static_argnames=("idle_continues",))
_advance = jax.jit(advance, static_argnames=("use_switcher", "lesser_evil"))
_continues = jax.jit(continues, static_argnames=("idle_continues",))


def _task(t: Task) -> tuple[int, int, int]:
    return CODE[t.command], t.lane, t.origin


def _jtask(t) -> tuple[int, int, int]:
    return int(t.command), int(t.lane), int(t.origin)


def _compare(jt, builder, where: str) -> None:
    assert _jtask(jt.task) == _task(builder.task), where
    assert _jtask(jt.target) == _task(builder.target), where
    assert int(jt.last_command) == CODE[builder._last_command], where
    assert int(jt.n_iocp) == builder._state.n_iocp, where
    fb = builder.feedback()
    assert bool(jt.has_feedback) == (fb is not None), where
    if fb is not None:
        assert int(jt.feedback_command) == CODE[fb.command], where
        assert int(jt.feedback_status) == STATUS[fb.status], where
    assert np.asarray(jt.stats).tolist() == list(dataclasses.astuple(builder.stats)), where


def _shadow(
    seed: int,
    recklessness: float,
    steps: int,
    use_switcher: bool = True,
    idle_continues: bool = False,
) -> dict:
    """Run the host loop's cadence for ``steps`` steps, shadowed by the JAX rules."""
    adapter = HighwayAdapter(HighwayConfig())
    # Table I's ACC (a constant-speed leader): the seeds below were chosen with it to reach
    # every rule in few steps, and the rules under test do not read the ACC.
    builder = highway_builder(
        num_samples=256,
        use_switcher=use_switcher,
        literal=("braking_leader",),
        idle_continues=idle_continues,
    )
    planner = HurriedDriverPlanner(recklessness=recklessness)
    obs = adapter.reset(seed)
    planner.reset(seed)
    builder.reset(obs, key=seed)
    seen: dict = {}
    spy_step = builder.switcher.step

    def spy(prev, target, state, x0, *args):  # args: the builder's assist_prev
        res, new = spy_step(prev, target, state, x0, *args)
        seen.update(res=res, before=state, x0=x0)
        return res, new

    builder.switcher.step = spy
    centres = jnp.asarray(obs.lane_centers, jnp.float32)
    jt = initial_tasks(jnp.int32(obs.ego_lane))
    since, modes, continued_idle = None, set(), [0]
    for k in range(steps):
        y = jnp.float32(obs.ego[1])
        if since is None or since >= 30:
            fb = builder.feedback() if use_switcher else None
            command = planner.plan(obs, fb).command
            code = jnp.int32(CODE[command])
            going_on = builder.continues(command, obs)
            assert bool(_continues(jt, code, y, centres, idle_continues)) == going_on
            idle_mid = command.name == "IDLE" and builder.lane_change_in_progress(obs)
            continued_idle[0] += idle_mid and going_on
            builder.request(command, obs)
            jt = _request(jt, code, y, centres, idle_continues)
            _compare(jt, builder, f"seed {seed} step {k} after request {command}")
            since = 0
        origin = builder.task.origin
        u, report = builder.step(obs)
        res, before = seen["res"], seen["before"]
        keep = builder.composer(builder.assigner.assign(Task.keep(origin), obs))
        back = check_feasibility(keep, seen["x0"], before.solver.nominal, before.solver.u_prev)
        out = Outcome(
            jnp.int32(int(res.mode)),
            jnp.bool_(res.feasible),
            jnp.float32(res.feasibility.excess),
            back.feasible,
            back.excess,
        )
        jt, status = _advance(
            jt,
            out,
            y,
            jnp.int32(obs.ego_lane),
            centres,
            use_switcher=use_switcher,
            lesser_evil=builder.switcher.lesser_evil,
        )
        where = f"seed {seed} step {k} after step ({res.mode.name})"
        _compare(jt, builder, where)
        assert int(status) == STATUS[report.status], where
        modes.add(res.mode.name)
        since += report.status is not SwitchStatus.ASSISTED
        obs, info = adapter.step(float(u[0]), float(u[1]))
        if info.done:
            break
    adapter.close()
    stats = dataclasses.asdict(builder.stats)
    return {"stats": stats, "modes": modes, "continued_idle": continued_idle[0]}


def test_rules_follow_the_host_builder_step_by_step():
    totals: dict = {}
    modes: set = set()
    # Two short episodes at recklessness 1 between them go through every rule (the first
    # step of each in brackets): seed 173 the lesser-evil rule (0), a declined abort (1), a
    # completion (11) and a rejected lane change (148); seed 154 an assisted lane change
    # (61) and an IDLE mid-manoeuvre (91). 280 steps in all, where the one episode that had
    # them all (seed 105) took 560 (its last, the IDLE mid-manoeuvre, at 541). Seed 154
    # runs with idle_continues, so its IDLE continues the lane change (the direct-mode test
    # below has an IDLE mid-manoeuvre become "keep the target lane").
    continued = 0
    for seed, recklessness, steps, idle in ((173, 1.0, 170, False), (154, 1.0, 110, True)):
        out = _shadow(seed, recklessness, steps, idle_continues=idle)
        for name, value in out["stats"].items():
            totals[name] = totals.get(name, 0) + value
        modes |= out["modes"]
        continued += out["continued_idle"]
    # the shadowed episodes went through the paths the rules have (not vacuous)
    assert {"TARGET", "IOCP"} <= modes, modes
    names = ("completed", "assisted", "rejected", "lesser_evil", "abort_declined")
    for name in (*names, "idle_in_lane_change"):
        assert totals[name] > 0, totals
    assert continued > 0  # the host continued an IDLE mid-manoeuvre, and the rules with it


def test_direct_mode_rules_follow_the_host_builder():
    # seed 152: two lane changes accepted directly (steps 0 and 30), a completion (11) and
    # an IDLE mid-manoeuvre (60) in 80 steps (seed 103 took 250 for one change)
    out = _shadow(152, 1.0, 80, use_switcher=False)
    for name in ("accepted_directly", "completed", "idle_in_lane_change"):
        assert out["stats"][name] > 0, out["stats"]
    assert out["continued_idle"] == 0  # without idle_continues: "keep the target lane"


def test_a_task_solved_as_it_is_though_infeasible_is_infeasible_not_rejected():
    # Mode.PREV with no switch pending (self_iocp=False, or n_max steps of iOCP(O, O)) is
    # the host's SwitchStatus.INFEASIBLE; with a switch pending it is the rejection.
    from mpcbuilder.driving.closed_loop.tasks import STAT_NAMES, TaskCode
    from mpcbuilder.switcher import Mode

    keep = initial_tasks(jnp.int32(1))
    left = keep._replace(target=TaskCode(jnp.int32(codes.LANE_LEFT), jnp.int32(0), jnp.int32(1)))
    out = Outcome(jnp.int32(Mode.PREV), jnp.bool_(False), jnp.float32(1.0), True, 0.0)
    centres = jnp.array([0.0, 4.0, 8.0])
    for tasks, expected in ((keep, SwitchStatus.INFEASIBLE), (left, SwitchStatus.REJECTED)):
        new, status = _advance(tasks, out, jnp.float32(4.0), jnp.int32(1), centres)
        assert codes.STATUSES[int(status)] is expected
        assert _jtask(new.target) == _jtask(keep.task)  # nothing pending afterwards
        rejected = int(new.stats[STAT_NAMES.index("rejected")])
        assert rejected == (expected is SwitchStatus.REJECTED)  # only a request is counted
