"""The JAX hurried driver (:mod:`planner.hurried_jax`) decides as the host planner does.

Both are fed the same scene, the same feedback and the same uniform draws (the host's
``_rng`` is replaced by a stream of pre-drawn numbers), on real highway-env episodes and
on hand-built scenes whose numbers are written out.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpcbuilder.driving.batched.gaps import LaneGapArrays
from mpcbuilder.driving.closed_loop.codes import (
    COMMANDS,
    FEASIBLE,
    IDLE,
    LANE_LEFT,
    LANE_RIGHT,
    STATUSES,
)
from mpcbuilder.driving.commands import Command
from mpcbuilder.driving.envs.gaps import lane_gaps
from mpcbuilder.driving.envs.highway import HighwayAdapter, HighwayConfig
from mpcbuilder.driving.feedback import Feedback, SwitchStatus
from mpcbuilder.driving.scene import Observation
from planner.hurried import HurriedDriverPlanner
from planner.hurried_jax import (
    HurriedMemory,
    hurried_params,
    initial_memory,
    plan,
    plan_with_key,
)

# benchmarks/ is not an installed package: its SimpleDriver (IDM + highway-env's
# lane-change steering) drives the ego.
sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from benchmarks.calibration import SimpleDriver  # noqa: E402

LANES = (0.0, 4.0, 8.0)
PLAN = jax.jit(plan)
INF = math.inf


# -- host <-> arrays -------------------------------------------------------------------------


class Stream:
    """Stands in for the host planner's ``_rng``: ``random()`` returns the next number."""

    def __init__(self) -> None:
        self.values: list[float] = []
        self.used = 0

    def load(self, values) -> None:
        self.values, self.used = [float(v) for v in values], 0

    def random(self) -> float:
        value = self.values[self.used]
        self.used += 1
        return value


def host_planner(recklessness: float, **kwargs) -> tuple[HurriedDriverPlanner, Stream]:
    planner = HurriedDriverPlanner(recklessness=recklessness, **kwargs)
    planner.reset(0)
    stream = Stream()
    planner._rng = stream
    return planner, stream


def gap_arrays(obs: Observation) -> LaneGapArrays:
    """The host's ``lane_gaps`` of every lane as :class:`LaneGapArrays` (float32)."""
    rows = [lane_gaps(obs, lane) for lane in range(obs.n_lanes)]

    def row(v):
        return np.zeros(4) if v is None else np.asarray(v, float)

    f32 = np.float32
    return LaneGapArrays(
        front=np.array([g.front_gap for g in rows], f32),
        rear=np.array([g.rear_gap for g in rows], f32),
        ttc=np.array([g.ttc_front for g in rows], f32),
        leader=np.array([row(g.leader) for g in rows], f32),
        follower=np.array([row(g.follower) for g in rows], f32),
        has_leader=np.array([g.leader is not None for g in rows]),
        has_follower=np.array([g.follower is not None for g in rows]),
    )


def feedback_arrays(feedback: Feedback | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if feedback is None:
        return np.bool_(False), np.int32(IDLE), np.int32(FEASIBLE)
    return (
        np.bool_(True),
        np.int32(COMMANDS.index(feedback.command)),
        np.int32(STATUSES.index(feedback.status)),
    )


def jax_inputs(obs: Observation, feedback: Feedback | None, uniforms) -> tuple:
    """Everything after ``(params, memory)`` in :func:`plan`, from a host observation."""
    return (
        gap_arrays(obs),
        np.float32(obs.ego[1]),
        np.asarray(obs.lane_centers, np.float32),
        np.int32(obs.ego_lane),
        np.float32(obs.time),
        *feedback_arrays(feedback),
        np.asarray(uniforms, np.float32),
    )


def host_memory(planner: HurriedDriverPlanner, n_lanes: int) -> dict[str, np.ndarray]:
    """The host's ``_Memory`` in :class:`HurriedMemory`'s encoding."""
    mem = planner._mem

    def code(i):
        return -1 if i is None else i

    cooldown = np.full(n_lanes, -np.inf, np.float32)
    for lane, until in mem.cooldown.items():
        cooldown[lane] = until
    return {
        "last_command": np.int32(
            -1 if mem.last_command is None else COMMANDS.index(mem.last_command)
        ),
        "last_target": np.int32(code(mem.last_target)),
        "rejection_read": np.bool_(mem.rejection_read),
        "pending_target": np.int32(code(mem.pending_target)),
        "pending_since": np.float32(mem.pending_since),
        "blocked_since": np.float32(np.nan if mem.blocked_since is None else mem.blocked_since),
        "cooldown": cooldown,
    }


def as_memory(fields: dict[str, np.ndarray]) -> HurriedMemory:
    return HurriedMemory(**{k: jnp.asarray(v) for k, v in fields.items()})


MEMORY_FIELDS = (
    "last_command",
    "last_target",
    "rejection_read",
    "pending_target",
    "pending_since",
    "blocked_since",
    "cooldown",
)


def differences(decision, planner, command, info, memory) -> list[str]:
    """What the JAX outputs get wrong against the host's decision and memory ([] if none)."""
    n_lanes = np.shape(memory.cooldown)[-1]
    want = {
        "command": COMMANDS.index(decision.command),
        "target_lane": decision.info["target_lane"],
        "ignored_gap": decision.info["ignored_gap"],
        "repeat": decision.info["repeat"],
        "gap_draws": decision.info["gap_draws"],
        "front_gap": np.float32(decision.info.get("front_gap", np.nan)),
        "rear_gap": np.float32(decision.info.get("rear_gap", np.nan)),
        **host_memory(planner, n_lanes),
    }
    got = {"command": command, **info, **{k: getattr(memory, k) for k in MEMORY_FIELDS}}
    return [
        f"{k}: host {want[k]!r}, jax {np.asarray(got[k])!r}"
        for k in want
        if not np.array_equal(np.asarray(want[k]), np.asarray(got[k]), equal_nan=True)
    ]


def decide_both(planner, stream, params, memory, obs, feedback, uniforms):
    """One call of each planner on the same inputs: host decision, JAX outputs, mismatches."""
    stream.load(uniforms)
    decision = planner.plan(obs, feedback)
    command, info, memory = PLAN(params, memory, *jax_inputs(obs, feedback, uniforms))
    return decision, memory, differences(decision, planner, command, info, memory)


# -- real episodes ---------------------------------------------------------------------------

RECKLESSNESS = (0.0, 0.12, 1.0)
SEEDS = (0, 1, 2)
STEPS, CADENCE = 300, 10  # 15 s at 20 Hz, a decision every 0.5 s (exact in float32)
LEAD = 0.12  # the planner whose FEASIBLE lane changes the ego carries out
ROTATION = (SwitchStatus.ASSISTED, SwitchStatus.REJECTED, SwitchStatus.FEASIBLE)


class Twin:
    """A host planner and its JAX twin on one episode, with synthesized feedback.

    A lane-change command is answered ASSISTED, REJECTED, FEASIBLE in rotation; after an
    IDLE command the next feedback is, in turn, none, (IDLE, FEASIBLE), or the last
    lane-change report again (a stale one: ASSISTED asks for a repeat, REJECTED must not
    teach twice).
    """

    def __init__(self, recklessness: float, seed: int, n_lanes: int) -> None:
        self.planner, self.stream = host_planner(recklessness)
        self.params = hurried_params(self.planner)
        self.memory = initial_memory(n_lanes)
        self.uniforms = np.random.default_rng([seed, int(recklessness * 100)])
        self.feedback: Feedback | None = None
        self.last_report: Feedback | None = None
        self.lane_changes = self.idle_replies = 0
        self.mismatches: list[str] = []
        self.counts = dict.fromkeys(
            ("calls", "lane_changes", "repeats", "blocked_waits", "finishing", "cooldowns",
             "cooldown_skips", "gap_draws", "ignored_gaps", "stale_rejections"),
            0,
        )  # fmt: skip

    def call(self, obs: Observation) -> tuple[Command, int, SwitchStatus | None]:
        uniforms = self.uniforms.random(4, dtype=np.float32)
        mem = self.planner._mem
        cooldowns_before = dict(mem.cooldown)
        stale_rejection = (
            self.feedback is not None
            and self.feedback.status is SwitchStatus.REJECTED
            and self.feedback.command is mem.last_command
            and mem.rejection_read
        )
        decision, self.memory, bad = decide_both(
            self.planner, self.stream, self.params, self.memory, obs, self.feedback, uniforms
        )
        self.mismatches += [f"t={obs.time}: {b}" for b in bad]
        info, c = decision.info, self.counts
        c["calls"] += 1
        waits = c["blocked_waits"]
        c["repeats"] += info["repeat"]
        fresh_change = decision.command.is_lane_change and not info["repeat"]
        c["lane_changes"] += fresh_change
        c["cooldowns"] += mem.cooldown != cooldowns_before
        cooling = [mem.cooldown.get(obs.ego_lane + k, -INF) > obs.time for k in (-1, 1)]
        c["gap_draws"] += info["gap_draws"]
        c["ignored_gaps"] += info["ignored_gap"]
        c["stale_rejections"] += stale_rejection
        if decision.command is Command.IDLE:
            off = abs(obs.ego[1] - obs.lane_centers[obs.ego_lane]) > 1.0
            finishing = off or mem.pending_target is not None
            c["finishing"] += finishing
            c["blocked_waits"] += not finishing and mem.blocked_since is not None
        # rule 4 ran with a neighbour lane cooling down: a rejected lane was skipped
        c["cooldown_skips"] += any(cooling) and (fresh_change or c["blocked_waits"] > waits)
        # the next call's feedback
        status = None
        if decision.command.is_lane_change:
            status = ROTATION[self.lane_changes % 3]
            self.lane_changes += 1
            self.feedback = self.last_report = Feedback(decision.command, status)
        else:
            choice = self.idle_replies % 3
            self.idle_replies += 1
            idle_ok = Feedback(Command.IDLE, SwitchStatus.FEASIBLE)
            self.feedback = (None, idle_ok, self.last_report)[choice]
        return decision.command, info["target_lane"], status


@pytest.fixture(scope="module")
def episodes() -> dict[float, list[Twin]]:
    adapter = HighwayAdapter(HighwayConfig())  # the paper's scene
    driver = SimpleDriver()
    twins: dict[float, list[Twin]] = {r: [] for r in RECKLESSNESS}
    for seed in SEEDS:
        obs = adapter.reset(seed=seed)
        pair = {r: Twin(r, seed, obs.n_lanes) for r in RECKLESSNESS}
        for r in RECKLESSNESS:
            twins[r].append(pair[r])
        target = obs.ego_lane
        for step in range(STEPS):
            if step % CADENCE == 0:
                for r in RECKLESSNESS:
                    command, lane, status = pair[r].call(obs)
                    if r == LEAD and command.is_lane_change and status is SwitchStatus.FEASIBLE:
                        target = lane
            obs, info = adapter.step(*driver.control(obs, target))
            if info.done:
                break
    adapter.close()
    return twins


@pytest.mark.parametrize("recklessness", RECKLESSNESS)
def test_same_decisions_as_the_host_on_highway_episodes(episodes, recklessness):
    twins = episodes[recklessness]
    for twin in twins:
        assert not twin.mismatches, "\n".join(twin.mismatches[:20])
    total = {k: sum(t.counts[k] for t in twins) for k in twins[0].counts}
    # not vacuous: every rule and every memory path occurred
    for key in ("lane_changes", "repeats", "blocked_waits", "cooldowns", "cooldown_skips"):
        assert total[key] > 0, (key, total)
    if recklessness > 0:
        assert total["ignored_gaps"] > 0, total
    else:
        assert total["ignored_gaps"] == 0, total
    assert total["calls"] >= 60, total


def test_the_episodes_cover_finishing_draws_and_stale_reports(episodes):
    total = {
        k: sum(t.counts[k] for r in RECKLESSNESS for t in episodes[r])
        for k in episodes[LEAD][0].counts
    }
    assert total["finishing"] > 0, total
    assert total["gap_draws"] > 0, total
    assert total["stale_rejections"] > 0, total


# -- hand-built scenes -----------------------------------------------------------------------


def scene(ego_lane: int, vehicles, t: float = 0.0, v: float = 25.0) -> Observation:
    """Ego at x = 0 in ``ego_lane``; vehicles as (x, lane, speed)."""
    rows = [(x, LANES[lane], speed, 0.0) for x, lane, speed in vehicles]
    return Observation(t, ego=(0.0, LANES[ego_lane], 0.0, v), vehicles=rows, lane_centers=LANES)


def both(obs, uniforms, recklessness=0.5, feedback=None, planner=None, memory=None):
    """Host and JAX on one scene: (host decision, jax (command, info, memory), stream)."""
    if planner is None:
        planner, stream = host_planner(recklessness)
        memory = initial_memory(3)
    else:
        stream = planner._rng
    params = hurried_params(planner)
    decision, new_memory, bad = decide_both(
        planner, stream, params, memory, obs, feedback, uniforms
    )
    assert not bad, bad
    return decision, new_memory, stream


# Middle lane behind a car doing 18 m/s 10 m ahead (expected speed 18 + 0 / 5 = 18 m/s).
SLOW = (10.0 + 5.0, 1, 18.0)


@pytest.mark.parametrize(
    ("uniforms", "expected"),
    [((0.7, 0.3, 0.9, 0.9), LANE_RIGHT), ((0.3, 0.7, 0.9, 0.9), LANE_LEFT)],
)
def test_a_tie_between_equally_fast_lanes_is_the_tie_uniform(uniforms, expected):
    # Both neighbours empty: 30 m/s each, a tie; the smaller tie-break goes first.
    decision, memory, stream = both(scene(1, [SLOW]), uniforms)
    assert COMMANDS.index(decision.command) == expected
    assert stream.used == 2  # two tie-breaks, no gap draw
    assert decision.info["gap_draws"] == 0 and not decision.info["ignored_gap"]
    assert int(memory.pending_target) == (0 if expected == LANE_LEFT else 2)


# Left lane empty but a follower 7 m behind (bumper gap 2 m < 5 m): 30 m/s, closed.
# Right lane: a car 25 m ahead at 20 m/s: 20 + (20 - 10) / 5 = 22 m/s >= 18 + 1, open.
LEFT_CLOSED_RIGHT_OPEN = scene(1, [SLOW, (-7.0, 0, 26.0), (25.0, 2, 20.0)])
# Right lane closed too: a follower 6 m behind (bumper gap 1 m).
BOTH_CLOSED = scene(1, [SLOW, (-7.0, 0, 26.0), (25.0, 2, 20.0), (-6.0, 2, 24.0)])


@pytest.mark.parametrize(
    ("obs", "uniforms", "command", "ignored", "draws", "used"),
    [
        # n_q = 2: the first (left, faster) closed, recklessness draw uniforms[2]
        (LEFT_CLOSED_RIGHT_OPEN, (0.1, 0.2, 0.4, 0.0), LANE_LEFT, True, 1, 3),
        (LEFT_CLOSED_RIGHT_OPEN, (0.1, 0.2, 0.6, 0.0), LANE_RIGHT, False, 1, 3),
        # both closed: second draw uniforms[3]
        (BOTH_CLOSED, (0.1, 0.2, 0.6, 0.4), LANE_RIGHT, True, 2, 4),
        (BOTH_CLOSED, (0.1, 0.2, 0.6, 0.9), IDLE, False, 2, 4),
    ],
)
def test_recklessness_draws_follow_the_tie_breaks(obs, uniforms, command, ignored, draws, used):
    decision, _, stream = both(obs, uniforms, recklessness=0.5)
    assert COMMANDS.index(decision.command) == command
    assert decision.info["ignored_gap"] == ignored and decision.info["gap_draws"] == draws
    assert stream.used == used


@pytest.mark.parametrize(
    ("uniforms", "command"), [((0.9, 0.3, 0.9, 0.9), LANE_RIGHT), ((0.3, 0.9, 0.3, 0.3), IDLE)]
)
def test_one_qualifying_lane_moves_the_recklessness_draw_to_uniforms_1(uniforms, command):
    # Leftmost lane behind the slow car; lane 1 empty (30 m/s) but a follower 6 m behind.
    obs = scene(0, [(15.0, 0, 18.0), (-6.0, 1, 24.0)])
    decision, _, stream = both(obs, uniforms, recklessness=0.5)
    assert COMMANDS.index(decision.command) == command and decision.info["gap_draws"] == 1
    assert stream.used == 2


def test_rejection_cooldown_and_assisted_repeat_by_the_numbers():
    planner, _ = host_planner(0.0, retry_cooldown=5.0)
    memory = initial_memory(3)
    u = (0.3, 0.7, 0.5, 0.5)
    d, memory, _ = both(scene(1, [SLOW], t=1.0), u, planner=planner, memory=memory)
    assert d.command is Command.LANE_LEFT
    assisted = Feedback(Command.LANE_LEFT, SwitchStatus.ASSISTED)
    d, memory, _ = both(
        scene(1, [SLOW], t=1.5), u, feedback=assisted, planner=planner, memory=memory
    )
    assert d.command is Command.LANE_LEFT and d.info["repeat"]
    rejected = Feedback(Command.LANE_LEFT, SwitchStatus.REJECTED)
    d, memory, _ = both(
        scene(1, [SLOW], t=2.0), u, feedback=rejected, planner=planner, memory=memory
    )
    assert d.command is Command.LANE_RIGHT  # lane 0 cools down until 7.0
    assert memory.cooldown.tolist() == [7.0, -INF, -INF] and not bool(memory.rejection_read)
    # a report about another command teaches nothing; the right lane's one is for later
    d, memory, _ = both(
        scene(1, [SLOW], t=6.5), u, feedback=rejected, planner=planner, memory=memory
    )
    assert d.command is Command.IDLE  # pending lane change to lane 2 (not finished)
    assert int(memory.pending_target) == 2
    rejected_right = Feedback(Command.LANE_RIGHT, SwitchStatus.REJECTED)
    d, memory, _ = both(
        scene(1, [SLOW], t=6.5), u, feedback=rejected_right, planner=planner, memory=memory
    )
    assert d.command is Command.IDLE  # both lanes cooling down: no option, a blocked wait
    assert memory.cooldown.tolist() == [7.0, -INF, 11.5] and bool(memory.rejection_read)
    assert float(memory.blocked_since) == 6.5
    d, memory, _ = both(scene(1, [SLOW], t=7.0), u, planner=planner, memory=memory)
    assert d.command is Command.LANE_LEFT  # "until 7.0" is over at 7.0


def test_impatience_starts_at_exactly_patience():
    # Every lane's leader does 18 m/s 10 m ahead: 18 m/s everywhere, no lane 1 m/s faster;
    # after 4 s blocked the driver takes one only about as fast (-1 m/s).
    planner, _ = host_planner(0.0, patience=4.0)
    memory, u = initial_memory(3), (0.3, 0.7, 0.5, 0.5)
    cars = [SLOW, (15.0, 0, 18.0), (15.0, 2, 18.0)]
    for t, command in ((0.0, Command.IDLE), (3.5, Command.IDLE), (4.0, Command.LANE_LEFT)):
        d, memory, _ = both(scene(1, cars, t=t), u, planner=planner, memory=memory)
        assert d.command is command, t
    assert np.isnan(float(memory.blocked_since))  # a new lane, a new patience


# -- jit and vmap ----------------------------------------------------------------------------


def random_scene(rng: np.random.Generator, t: float) -> Observation:
    """Cars around the ego, everybody up to about a metre off a lane centre; mostly the
    ego in the middle lane behind a slow car, so that rules 4 and 5 run often."""
    lane = 1 if rng.random() < 0.6 else int(rng.choice([0, 2]))
    rows = [
        (rng.uniform(-30, 50), LANES[rng.integers(3)] + rng.normal(0, 0.5), rng.uniform(15, 28), 0)
        for _ in range(rng.integers(0, 10))
    ]
    if rng.random() < 0.7:
        rows.append((rng.uniform(8, 30), LANES[lane], rng.uniform(15, 24), 0))
    ego = (0.0, LANES[lane] + rng.normal(0, 0.6), 0.0, 25.0)
    return Observation(t, ego=ego, vehicles=np.reshape(rows, (-1, 4)), lane_centers=LANES)


def random_feedback(rng: np.random.Generator, last: Command) -> Feedback | None:
    """None, or a random status about the last command (mostly) or about any command."""
    r = rng.random()
    if r < 0.2:
        return None
    command = last if r < 0.8 else COMMANDS[rng.integers(3)]
    return Feedback(command, STATUSES[rng.integers(3)])


@pytest.mark.parametrize("recklessness", RECKLESSNESS)
def test_same_decisions_as_the_host_on_random_scene_sequences(recklessness):
    rng = np.random.default_rng([7, int(100 * recklessness)])
    planner, stream = host_planner(recklessness, patience=2.0)
    params, memory = hurried_params(planner), initial_memory(3)
    feedback, seen = None, set()
    for k in range(300):
        obs = random_scene(rng, 0.5 * k)
        decision, memory, bad = decide_both(
            planner, stream, params, memory, obs, feedback, rng.random(4, dtype=np.float32)
        )
        assert not bad, (k, bad)
        info = decision.info
        seen.add((decision.command, info["repeat"], info["ignored_gap"], info["gap_draws"]))
        feedback = random_feedback(rng, decision.command)
    lane_changes = {(c, r) for c, r, _, _ in seen if c.is_lane_change}
    assert len(lane_changes) == 4, seen  # both directions, new and repeated
    # a second draw needs the first one to fail: never at recklessness 1
    assert {d for *_, d in seen} == ({0, 1} if recklessness == 1 else {0, 1, 2}), seen
    assert any(ignored for _, _, ignored, _ in seen) == (recklessness > 0), seen


def random_situation(rng: np.random.Generator) -> tuple:
    """A host planner after a few random calls, and the next call's host inputs."""
    planner, stream = host_planner(float(rng.choice([0.0, 0.3, 1.0])), patience=1.0)
    last = Command.IDLE
    for k in range(rng.integers(0, 8)):
        stream.load(rng.random(4))
        last = planner.plan(random_scene(rng, 0.5 * k), random_feedback(rng, last)).command
    u = rng.random(4).astype(np.float32)
    return planner, random_scene(rng, 4.0), random_feedback(rng, last), u


def batch_of(situations) -> tuple[list, tuple]:
    """Per-situation ``plan`` arguments and the same stacked along a batch axis."""
    args = [
        (hurried_params(p), as_memory(host_memory(p, 3)), *jax_inputs(o, f, u))
        for p, o, f, u in situations
    ]
    return args, jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *args)


def test_jit_vmap_is_the_one_by_one_result_and_compiles_once():
    traces = []

    @jax.jit
    def batched(*args):
        traces.append(1)
        return jax.vmap(plan)(*args)

    rng = np.random.default_rng(5)
    for _ in range(2):  # a second batch of other numbers: no retrace
        situations = [random_situation(rng) for _ in range(8)]
        single, stacked = batch_of(situations)
        out = batched(*stacked)
        for i, (args, (planner, obs, fb, u)) in enumerate(zip(single, situations, strict=True)):
            one = PLAN(*args)
            jax.tree.map(
                lambda a, b, i=i: np.testing.assert_array_equal(np.asarray(a)[i], np.asarray(b)),
                out,
                one,
            )
            # and the host agrees on the same inputs
            stream = planner._rng
            stream.load(u)
            decision = planner.plan(obs, fb)
            assert not differences(decision, planner, *one)
    assert len(traces) == 1


def test_plan_with_key_is_plan_with_the_keys_uniforms():
    planner, _ = host_planner(0.5)
    params, memory = hurried_params(planner), initial_memory(3)
    inputs = jax_inputs(BOTH_CLOSED, None, np.zeros(4))[:-1]
    key = jax.random.key(3)
    got = jax.jit(plan_with_key)(params, memory, *inputs, key)
    want = PLAN(params, memory, *inputs, jax.random.uniform(key, (4,)))
    jax.tree.map(np.testing.assert_array_equal, got, want)


def test_params_refuse_speed_commands_and_copy_every_setting():
    with pytest.raises(ValueError, match="speed_commands"):
        hurried_params(HurriedDriverPlanner(speed_commands=True))
    p = hurried_params(HurriedDriverPlanner(recklessness=0.3, look_ahead=33.0, min_gap=4.5))
    assert (float(p.recklessness), float(p.look_ahead), float(p.min_gap)) == (
        pytest.approx(0.3),
        33.0,
        4.5,
    )
    assert all(leaf.dtype == jnp.float32 and leaf.shape == () for leaf in jax.tree.leaves(p))


def test_the_recklessness_rate_per_too_small_gap_is_the_recklessness():
    """Keys drawn as the in-graph loop draws them (``fold_in(key(seed), 1)``, then one
    split per step) make the planner reckless at its rate. The scene: lane 1 blocked by a
    15 m/s leader 10 m ahead, both neighbours free ahead, lane 0 with a follower 2 m behind
    (too small). The tie-break puts lane 0 first half the time, and then one draw decides,
    so the reckless fraction is 0.5 * 0.12 = 0.06 with a draw in half the plans. The
    numbers are seeded: 10^5 plans, a binomial sd of 0.00075."""
    inf = jnp.inf
    gaps = LaneGapArrays(
        front=jnp.array([inf, 10.0, inf]),
        rear=jnp.array([2.0, inf, inf]),
        ttc=jnp.full((3,), inf),
        leader=jnp.array([[0.0, 0, 0, 0], [15.0, 4.0, 15.0, 0], [0, 0, 0, 0]]),
        follower=jnp.array([[-7.0, 0.0, 25.0, 0], [0, 0, 0, 0], [0, 0, 0, 0]]),
        has_leader=jnp.array([False, True, False]),
        has_follower=jnp.array([True, False, False]),
    )
    params = hurried_params(HurriedDriverPlanner(recklessness=0.12))

    def one(key):
        _, info, _ = plan_with_key(
            params,
            initial_memory(3),
            gaps,
            4.0,
            jnp.array([0.0, 4.0, 8.0]),
            1,
            0.0,
            False,
            IDLE,
            0,
            key,
        )
        return info["gap_draws"], info["ignored_gap"]

    def step_keys(seed):
        def split(k, _):
            k, sub = jax.random.split(k)
            return k, sub

        return jax.lax.scan(split, jax.random.fold_in(jax.random.key(seed), 1), None, 1000)[1]

    keys = jax.vmap(step_keys)(jnp.arange(1000, 1100)).reshape(-1)
    draws, ignored = jax.vmap(one)(keys)
    assert abs(float(draws.mean()) - 0.5) < 4 * math.sqrt(0.25 / keys.shape[0])
    assert abs(float(ignored.mean()) - 0.06) < 4 * math.sqrt(0.06 * 0.94 / keys.shape[0])
    # per too-small gap met, the recklessness itself
    assert abs(float(ignored.sum() / draws.sum()) - 0.12) < 0.01
