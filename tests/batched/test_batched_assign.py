"""The batched assigner (``mpcbuilder.driving.batched``) against the host MPC Builder.

Real highway-env scenes (the project's scenario, a few seeds, snapshots along a short drive
with a fixed action) are read both as the host :class:`Observation` (``HighwayAdapter``) and
as a JAX traffic scene (``scene_from_env``). For every task kind (keep the lane, change
left, change right where the lane exists) the superset OCP of :func:`assign` must be the
host's ``Composer()(highway_assigner().assign(task, obs))``: the chosen options carry the
host's numbers, and for random input sequences the stage costs, the MPPI costs and the
feasibility check agree to float32 tolerances. Then: a vmap over a batch equals the
one-by-one results, and one compilation serves every number and task.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

jax = pytest.importorskip("jax")
pytest.importorskip("highway_env")

import jax.numpy as jnp  # noqa: E402

from mpcbuilder import OCP, Penalty, check_feasibility  # noqa: E402
from mpcbuilder.driving import Composer  # noqa: E402
from mpcbuilder.driving.batched import (  # noqa: E402
    LATERAL,
    LONGITUDINAL,
    assign,
    assign_batch,
    observe,
    task_arrays,
    templates,
)
from mpcbuilder.driving.commands import Command  # noqa: E402
from mpcbuilder.driving.envs.highway import HighwayConfig  # noqa: E402
from mpcbuilder.driving.envs.highway_setup import highway_assigner  # noqa: E402
from mpcbuilder.driving.tasks import Task  # noqa: E402
from mpcbuilder.driving.traffic import scene_from_env  # noqa: E402
from mpcbuilder.primitives import AdaptiveCruise, LaneChange  # noqa: E402
from tests.batched.drives import snapshots  # noqa: E402

#: ``(scenario, seeds, steps at which the scene is read, the ego's fixed (a, delta))``. The
#: paper's congested scenario always has a leader within ACC's reach; the lighter one
#: (density 1) gives constant-speed cases, one crossing the ACC threshold (seed 0, 1.5 s).
DRIVES = (
    (HighwayConfig(), (0, 1, 2), (0, 15, 30), (1.5, 0.0)),
    (HighwayConfig(density=1.0), (0, 3), (20, 30, 40), (0.0, 0.0)),
)
CONFIG = HighwayConfig()  # the adapter's perception range is the same in both
PENALTIES = (Penalty(quadratic=1.0), Penalty(count="primitive"))  # tuned, literal
SEQUENCES = 16  # random input sequences per case


def tasks_of(obs) -> list[Task]:
    """Keep the ego's lane; change left and right where the lane exists."""
    lane = obs.ego_lane
    out = [Task.keep(lane)]
    for command, other in ((Command.LANE_LEFT, lane - 1), (Command.LANE_RIGHT, lane + 1)):
        if 0 <= other < obs.n_lanes:
            out.append(Task(command, other, lane))
    return out


@pytest.fixture(scope="module")
def cases():
    """``(obs, scene, road, task)`` for every snapshot and task."""
    out = []
    for config, seeds, steps, action in DRIVES:
        assert config.perception_range == CONFIG.perception_range
        for adapter, obs in snapshots(config, seeds, steps, action):
            scene, road = scene_from_env(adapter.unwrapped)
            out += [(obs, scene, road, task) for task in tasks_of(obs)]
    return out


TRACES = {"build": 0, "batch": 0}


def _build(scene, road, task, t):
    TRACES["build"] += 1  # runs once per trace
    return assign(observe(scene, road, CONFIG.perception_range), task, t)


def _build_batch(scenes, roads, tasks, t):
    TRACES["batch"] += 1
    seen = jax.vmap(observe, in_axes=(0, 0, None))(scenes, roads, CONFIG.perception_range)
    return assign_batch(seen, tasks, t)


BUILD = jax.jit(_build)
BUILD_BATCH = jax.jit(_build_batch)


@jax.jit
def evaluate(ocp: OCP, x0, us, u_prev):
    """Per input sequence: stage costs, MPPI costs, feasibility (flag, excess, amount, where)."""

    def one(u, up):
        cost = ocp.rollout(x0, u, up).cost
        mppi = jnp.stack([ocp.mppi_cost(x0, u, up, penalty=p) for p in PENALTIES])
        f = check_feasibility(ocp, x0, u, up)  # inside a trace: the pure check
        return cost, mppi, f.feasible, f.excess, f.amount, f.step, f.index

    return jax.vmap(one)(us, u_prev)


def sequences(seed: int, horizon: int):
    """Random input sequences from gentle to violent (steering and braking bounds)."""
    rng = np.random.default_rng(seed)
    scale = np.repeat(np.array([[0.5, 0.02], [2.0, 0.1], [4.0, 0.35], [1.0, 0.2]]), 4, 0)
    us = rng.normal(size=(SEQUENCES, horizon, 2)) * scale[:, None, :]
    us = np.clip(us, [-5.0, -np.pi / 4], [5.0, np.pi / 4]).astype(np.float32)
    u_prev = (rng.normal(size=(SEQUENCES, 2)) * scale).astype(np.float32)
    return jnp.asarray(us), jnp.asarray(u_prev)


def x0_of(obs) -> dict:
    return dict(zip(("x", "y", "theta", "v"), np.asarray(obs.ego, np.float32), strict=True))


def stripped(name: str) -> str:
    """A superset constraint name as the host OCP names it (the OneOf prefix dropped)."""
    head, _, rest = name.partition("/")
    return rest if head in (LATERAL, LONGITUDINAL) else name


def compare(cases, assigner, label: str, t=None, costs=None) -> dict:
    """Check every case against the host; return coverage counts and the largest errors.

    ``t``: the templates to build with (default: the host assigner's own); ``costs``: the
    case numbers whose costs and feasibility are compared too (default: all).
    """
    t = templates(assigner, Composer()) if t is None else t
    seen = {"lc": 0, "acc": 0, "cs": 0, "gap": 0, "feasible": 0, "infeasible": 0, "slots": 0}
    worst = {"numbers": 0.0, "cost": 0.0, "mppi": 0.0, "excess": 0.0, "amount": 0.0}
    for n, (obs, scene, road, task) in enumerate(cases):
        host = Composer()(assigner.assign(task, obs))
        mine = BUILD(scene, road, task_arrays(task), t)
        where = f"{label} case {n} ({task.describe()}, t={obs.time})"
        # the chosen options are the host's primitives with the host's numbers
        _, lat, lon, pv = mine.model.members
        _, h_lat, h_lon, h_pv = host.model.members
        assert int(lat.index) == isinstance(h_lat, LaneChange), where
        assert int(lon.index) == isinstance(h_lon, AdaptiveCruise), where
        pairs = [(lat.options[int(lat.index)], h_lat), (lon.options[int(lon.index)], h_lon)]
        for a, b in [*pairs, (pv, h_pv)]:
            assert type(a) is type(b), where
            for f in dataclasses.fields(b):
                va, vb = getattr(a, f.name), getattr(b, f.name)
                if f.metadata.get("static"):
                    assert va == vb, (where, f.name)
                    continue
                va, vb = np.asarray(va), np.asarray(vb)
                assert va.dtype == vb.dtype and va.shape == vb.shape, (where, f.name)
                if va.dtype == bool:
                    np.testing.assert_array_equal(va, vb, err_msg=f"{where} {f.name}")
                else:
                    np.testing.assert_allclose(va, vb, rtol=1e-6, err_msg=f"{where} {f.name}")
                    finite = np.isfinite(vb)
                    err = np.abs(va[finite] - vb[finite]) / np.maximum(1.0, np.abs(vb[finite]))
                    worst["numbers"] = max(worst["numbers"], float(err.max(initial=0.0)))
        for f in ("u_min", "u_max", "dt"):
            np.testing.assert_array_equal(getattr(mine, f), getattr(host, f))
        assert mine.horizon == host.horizon
        seen["lc"] += task.is_lane_change
        seen["gap"] += bool(task.is_lane_change and np.any(h_lat.gap_active))
        seen["acc" if isinstance(h_lon, AdaptiveCruise) else "cs"] += 1
        seen["slots"] += int(np.sum(h_pv.active))
        if costs is not None and n not in costs:
            continue
        # the same problem: costs, MPPI costs, feasibility for random input sequences
        us, u_prev = sequences(n, host.horizon)
        x0 = x0_of(obs)
        a = jax.device_get(evaluate(mine, x0, us, u_prev))
        b = jax.device_get(evaluate(host, x0, us, u_prev))
        for i, key, rtol in ((0, "cost", 1e-5), (1, "mppi", 1e-5), (3, "excess", 1e-4)):
            np.testing.assert_allclose(a[i], b[i], rtol=rtol, atol=1e-4, err_msg=f"{where} {key}")
            worst[key] = max(worst[key], float(np.max(np.abs(a[i] - b[i]) / np.maximum(1, b[i]))))
        np.testing.assert_array_equal(a[2], b[2], err_msg=f"{where} feasible")
        np.testing.assert_array_equal(a[5], b[5], err_msg=f"{where} step")
        np.testing.assert_allclose(a[4], b[4], atol=1e-4, err_msg=f"{where} amount")
        worst["amount"] = max(worst["amount"], float(np.max(np.abs(a[4] - b[4]))))
        names_a = mine.inequality_names() + mine.equality_names()
        names_b = host.inequality_names() + host.equality_names()
        for k in np.flatnonzero(~b[2]):  # the violated constraint is the host's
            assert stripped(names_a[a[6][k]]) == names_b[b[6][k]], where
        seen["feasible"] += int(np.sum(b[2]))
        seen["infeasible"] += int(np.sum(~b[2]))
    return {"seen": seen, "worst": worst}


def test_the_superset_ocp_is_the_host_ocp(cases):
    report = compare(cases, highway_assigner(), "tuned")
    seen = report["seen"]
    # guards: every branch of the rules was exercised, and the check said both answers
    assert len(cases) >= 15
    assert min(seen["lc"], seen["gap"], seen["acc"], seen["cs"]) > 0, seen
    assert seen["slots"] > 0 and seen["feasible"] > 0 and seen["infeasible"] > 0, seen
    print(report)


def test_literal_variants_work_unchanged(cases):
    # Table I's literal forms: Euclidean keep-out, the 20 m ACC gap, no closing-speed margin
    # (the numbers on every case, the costs on two: the primitives' code is the host's)
    report = compare(cases, highway_assigner(literal=True, n_slots=4), "literal", costs=(1,))
    seen = report["seen"]
    assert min(seen["lc"], seen["cs"], seen["acc"], seen["slots"], seen["infeasible"]) > 0, seen


def test_the_acc_reach_of_a_braking_leader_is_the_host_s(cases):
    """``engage_at_safe_distance`` (with a leader allowed to brake at 4 m/s^2): the ACC
    takes over farther ahead, in JAX as on the host."""
    braking = highway_assigner(leader_decel=4.0, engage_at_safe_distance=True)
    report = compare(cases, braking, "braking leader", costs=(1,))
    assert report["seen"]["acc"] > 0 and report["seen"]["cs"] > 0, report["seen"]


def test_the_measured_braking_of_the_leader_is_the_host_s(cases):
    """``predict_leader_braking``: the ACC's ``a_lead`` (``min(0, a)`` of the leader's
    acceleration in the last frame) in JAX is the host's, on scenes where leaders brake."""
    measured = highway_assigner(
        leader_decel=4.0, engage_at_safe_distance=True, predict_leader_braking=True
    )
    report = compare(cases, measured, "measured braking", costs=(1, 4))
    braking = [
        obs
        for obs, _, _, task in cases
        if isinstance(lon := measured.longitudinal(obs), AdaptiveCruise) and lon.a_lead < 0
    ]
    assert report["seen"]["acc"] > 0 and len(braking) > 0, report["seen"]


@pytest.mark.parametrize(
    "gap, paper_acc, braking_acc", [(70, 1, 1), (100, 0, 1), (139, 0, 1), (141, 0, 0)]
)
def test_the_acc_reach_by_hand(gap, paper_acc, braking_acc):
    """An ego at 28 m/s, a leader at 7 m/s ``gap`` m ahead (centre to centre) in its lane:
    2 d_ref = 2 (10 + 28) = 76 m; with the leader braking at 4 m/s^2 as the ego does,
    d_safe = 10 + (28^2 - 7^2) / 8 = 101.875 m, so the ACC reaches d_safe + d_ref =
    139.875 m."""
    from mpcbuilder.driving.batched.assign import longitudinal
    from mpcbuilder.driving.batched.observe import Perceived
    from mpcbuilder.driving.scene import Observation

    ego, leader = np.array([0.0, 0.0, 0.0, 28.0]), np.array([[gap, 0.0, 7.0, 0.0]])
    obs = Observation(0.0, ego, leader, np.array([0.0, 4.0, 8.0]))
    p = Perceived(
        jnp.asarray(ego), jnp.asarray(leader), jnp.array([True]), jnp.array([0.0, 4.0, 8.0])
    )
    paper = highway_assigner(literal=("braking_leader",))
    braking = highway_assigner(leader_decel=4.0, engage_at_safe_distance=True)
    for assigner, want in ((paper, paper_acc), (braking, braking_acc)):
        assert isinstance(assigner.longitudinal(obs), AdaptiveCruise) == bool(want)
        t = templates(assigner, Composer())
        assert int(longitudinal(p, t).index) == want


def stack(trees):
    return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


def test_the_kept_lane_s_leader_is_the_host_s(cases):
    """``task_lane_leader``: keeping a lane other than the ego's nearest (as on the way back
    from an evasion), the ACC follows that lane's leader when nearer, in JAX as on the host;
    the real scenes read with a keep task for every other lane too."""
    assigner = highway_assigner(task_lane_leader=True)
    scenes = {id(obs): (obs, scene, road) for obs, scene, road, _ in cases}
    extra = [
        (obs, scene, road, Task.keep(lane))
        for obs, scene, road in scenes.values()
        for lane in range(obs.n_lanes)
        if lane != obs.ego_lane
    ]
    report = compare(cases + extra, assigner, "task lane leader", costs=(1,))
    chosen = [assigner.leader_lane(obs, task) != obs.ego_lane for obs, _, _, task in extra]
    # guards: the kept lane's leader was taken on some cases and not on others
    assert 0 < sum(chosen) < len(chosen), (sum(chosen), len(chosen))
    assert report["seen"]["acc"] > 0, report["seen"]


def test_vmap_equals_one_by_one_and_compiles_once(cases):
    t = templates(highway_assigner(), Composer())
    picked = cases[1::2][:8] + cases[2::2][:8]
    assert len(picked) == 16
    before = TRACES["batch"]
    for batch in (picked[:8], picked[8:]):  # two batches: other scenes, other tasks
        assert len({c[3].is_lane_change for c in batch}) == 2
        scenes = stack([c[1] for c in batch])
        roads = stack([c[2] for c in batch])
        together = BUILD_BATCH(scenes, roads, task_arrays([c[3] for c in batch]), t)
        assert len(together) == 8
        for i, (_, scene, road, task) in enumerate(batch):
            alone = BUILD(scene, road, task_arrays(task), t)
            mine = together[i]
            assert jax.tree.structure(mine) == jax.tree.structure(alone)
            for x, y in zip(jax.tree.leaves(mine), jax.tree.leaves(alone), strict=True):
                assert x.dtype == y.dtype
                np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-6, atol=1e-6)
    assert TRACES["batch"] - before == 1 and BUILD_BATCH._cache_size() == 1


def test_one_compilation_for_every_task_and_number(cases):
    t = templates(highway_assigner(), Composer())
    traces = []

    def build(scene, road, task, t):  # a function of its own: a jit cache of its own
        traces.append(1)
        return _build(scene, road, task, t)

    build = jax.jit(build)
    structures = set()
    for _, scene, road, task in cases:
        structures.add(jax.tree.structure(build(scene, road, task_arrays(task), t)))
    kinds = {(c[3].command, c[3].lane) for c in cases}
    assert len(kinds) >= 5  # keep and change, in several lanes
    assert len(traces) == 1 and build._cache_size() == 1
    assert len(structures) == 1
    # new template numbers (another weight, another speed) are leaves too
    other = dataclasses.replace(t, constant_speed=dataclasses.replace(t.constant_speed, v_ref=20))
    build(*cases[0][1:3], task_arrays(cases[0][3]), other)
    assert len(traces) == 1


@pytest.mark.parametrize(
    "wrong", [{"v_ref": 29.0}, {"d_acc": 1.0, "time_gap": 0.0}], ids=["v_ref", "acc_threshold"]
)
def test_the_comparison_sees_a_wrong_template(cases, wrong):
    # the comparison can fail: templates off by one number are caught, the number itself
    # (v_ref, on the constant-speed cases) or the ACC-vs-CS choice it moves (the threshold)
    t = templates(highway_assigner(**wrong), Composer())
    with pytest.raises(AssertionError):
        compare(cases, highway_assigner(), "wrong", t=t, costs=())
