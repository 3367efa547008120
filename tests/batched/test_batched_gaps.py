"""The batched gaps (``mpcbuilder.driving.batched.gaps``) against the host's ``envs.gaps``.

Hand-built scenes with the answers worked out on paper (body overlap against nearest
centre, level cars, ties, masks, TTC's cases), then real highway-env scenes read both as
the host :class:`Observation` (``HighwayAdapter``) and as ``observe(scene_from_env(...))``
in float64, where every lane's gaps and every command's verdict must equal the host's
exactly, and a jit + vmap over a batch must equal the one-by-one results.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

jax = pytest.importorskip("jax")

import jax.numpy as jnp  # noqa: E402

from mpcbuilder.driving.batched import (  # noqa: E402
    LaneGapArrays,
    Perceived,
    lane_gaps,
    nearest_centre_gaps,
    unsafe_at_decision,
)
from mpcbuilder.driving.commands import Command  # noqa: E402
from mpcbuilder.driving.envs import gaps as host  # noqa: E402

INF = math.inf
LANES = (0.0, 4.0, 8.0)


def seen(ego, rows, valid=None, lanes=LANES) -> Perceived:
    rows = np.asarray(rows, np.float64).reshape(-1, 4)
    valid = np.ones(len(rows), bool) if valid is None else np.asarray(valid, bool)
    return Perceived(
        ego=jnp.asarray(ego, float),
        vehicles=jnp.asarray(rows, float),
        valid=jnp.asarray(valid),
        lane_centers=jnp.asarray(lanes, float),
    )


def listed(a) -> list:
    return np.asarray(a).tolist()


# --- hand-built scenes -------------------------------------------------------------------

EGO = (0.0, 4.0, 0.0, 25.0)  # lane 1, 25 m/s straight ahead


def test_a_straddling_car_is_in_two_lanes_for_the_metric_and_one_for_the_controller():
    # row 0: 20 m ahead, 2.1 m right of lane 1's centre (1.9 m left of lane 2's): its body
    # overlaps lanes 1 and 2 (2.1, 1.9 <= 2 + 1 = 3), its nearest centre is lane 2's.
    # row 1: 8 m behind, 1.5 m off lane 1 (2.5 m off lane 2): lanes 1 and 2; nearest lane 1.
    p = seen(EGO, [(20.0, 6.1, 20.0, 0.0), (-8.0, 5.5, 25.0, 0.0)])
    g = lane_gaps(p)
    # front 20 - 5 = 15, rear 8 - 5 = 3, closing 25 - 20 = 5 -> ttc 15 / 5 = 3
    assert listed(g.front) == [INF, 15.0, 15.0]
    assert listed(g.rear) == [INF, 3.0, 3.0]
    assert listed(g.ttc) == [INF, 3.0, 3.0]
    assert listed(g.has_leader) == [False, True, True]
    assert listed(g.has_follower) == [False, True, True]
    np.testing.assert_array_equal(g.leader, [[0, 0, 0, 0], p.vehicles[0], p.vehicles[0]])
    np.testing.assert_array_equal(g.follower, [[0, 0, 0, 0], p.vehicles[1], p.vehicles[1]])
    # nearest centre: the leader is lane 2's only, the follower lane 1's only
    assert listed(nearest_centre_gaps(p)) == [[INF, INF], [INF, 3.0], [15.0, INF]]


def test_the_reach_is_inclusive_and_ends_at_three_metres():
    # y = 7: exactly 3 m off lane 1 (in), 1 m off lane 2 (in); y = -3.5: 3.5 m off lane 0 (out)
    p = seen(EGO, [(30.0, 7.0, 25.0, 0.0), (-20.0, -3.5, 25.0, 0.0)])
    g = lane_gaps(p)
    assert listed(g.front) == [INF, 25.0, 25.0]
    assert listed(g.rear) == [INF, INF, INF]
    # a narrower lane shrinks the reach: 3 m lanes reach 2.5 m, so only lane 2 (1 m off)
    assert listed(lane_gaps(p, lane_width=3.0).front) == [INF, INF, 25.0]


def test_a_car_level_with_the_ego_leads_for_the_metric_and_follows_for_the_controller():
    # x = x_ego: a leader for body overlap (x >= x_ego), a follower for nearest centre
    # (x <= x_ego); the bumper gap is 0 - 5 = -5 either way, and a negative gap is ttc 0
    # even though the car pulls away (30 > 25 m/s).
    p = seen(EGO, [(0.0, 4.0, 30.0, 0.0)])
    g = lane_gaps(p)
    assert listed(g.front) == [INF, -5.0, INF]
    assert listed(g.rear) == [INF, INF, INF]
    assert listed(g.ttc) == [INF, 0.0, INF]
    assert listed(g.has_leader) == [False, True, False]
    assert not np.any(g.has_follower)
    assert listed(nearest_centre_gaps(p)) == [[INF, INF], [INF, -5.0], [INF, INF]]


def test_time_to_collision_cases():
    p = seen(
        EGO,
        [
            (30.0, 0.0, 28.0, 0.0),  # lane 0: opening (25 - 28 < 0) -> inf, gap 25
            (13.0, 4.0, 23.0, 0.0),  # lane 1: closing 2 m/s over 8 m -> 4 s
            (40.0, 8.0, 25.0, 0.0),  # lane 2: level speeds (closing 0) -> inf, gap 35
            (5.0, 4.0, 30.0, 0.0),  # lane 1 at 5 m: gap 0 -> ttc 0, though pulling away
        ],
    )
    g = lane_gaps(p)
    assert listed(g.front) == [25.0, 0.0, 35.0]
    assert listed(g.ttc) == [INF, 0.0, INF]
    g = lane_gaps(seen(EGO, [(13.0, 4.0, 23.0, 0.0)]))
    assert listed(g.ttc) == [INF, 4.0, INF]
    # the ego's forward speed is v cos(theta): heading atan2(3, 4) gives 25 * 0.8 = 20 m/s,
    # closing 20 - 10 = 10 m/s over 15 m -> 1.5 s (1.0 s if the speed were taken whole)
    tilted = (0.0, 4.0, math.atan2(3.0, 4.0), 25.0)
    g = lane_gaps(seen(tilted, [(20.0, 4.0, 10.0, 0.0)]))
    np.testing.assert_allclose(listed(g.ttc), [INF, 1.5, INF], rtol=1e-6)


def test_masked_rows_are_ignored():
    # The masked rows are nearer than every real car and one holds NaNs: none may count.
    p = seen(
        EGO,
        [
            (20.0, 4.0, 20.0, 0.0),
            (-8.0, 4.0, 25.0, 0.0),
            (6.0, 4.0, 0.0, 0.0),  # masked: would be the leader, gap 1
            (-1.0, 4.0, 0.0, 0.0),  # masked: would be the follower, gap -4
            (np.nan, np.nan, np.nan, np.nan),  # masked
        ],
        valid=[True, True, False, False, False],
    )
    g = lane_gaps(p)
    assert listed(g.front) == [INF, 15.0, INF]
    assert listed(g.rear) == [INF, 3.0, INF]
    assert listed(g.ttc) == [INF, 3.0, INF]
    np.testing.assert_array_equal(g.leader[1], [20.0, 4.0, 20.0, 0.0])
    np.testing.assert_array_equal(g.follower[1], [-8.0, 4.0, 25.0, 0.0])
    assert listed(nearest_centre_gaps(p)) == [[INF, INF], [15.0, 3.0], [INF, INF]]
    # nothing valid at all: no neighbours anywhere, zero rows
    g = lane_gaps(seen(EGO, np.asarray(p.vehicles)[:4], valid=[False] * 4))
    assert listed(g.front) == listed(g.rear) == listed(g.ttc) == [INF] * 3
    assert not np.any(g.has_leader) and not np.any(g.has_follower)
    assert not np.any(g.leader) and not np.any(g.follower)
    assert listed(nearest_centre_gaps(seen(EGO, np.zeros((2, 4)), [False] * 2))) == [[INF] * 2] * 3


def test_equal_x_ties_go_to_the_first_row():
    # Two leaders at x = 20 in lane 1 (the first at 20 m/s: ttc 15/5 = 3; the second at
    # 15 m/s would give 15/10 = 1.5), two followers at x = -10 (y 4.0 first, then 4.5),
    # behind a masked row at x = 20 that comes first and must not win the tie.
    rows = [
        (20.0, 4.0, 0.0, 0.0),  # masked
        (20.0, 4.0, 20.0, 0.0),
        (20.0, 4.5, 15.0, 0.0),
        (-10.0, 4.0, 25.0, 0.0),
        (-10.0, 4.5, 25.0, 1.0),
    ]
    g = lane_gaps(seen(EGO, rows, valid=[False, True, True, True, True]))
    assert listed(g.ttc) == [INF, 3.0, INF]
    assert listed(g.leader[1]) == [20.0, 4.0, 20.0, 0.0]
    assert listed(g.follower[1]) == [-10.0, 4.0, 25.0, 0.0]
    # lane 2 only has the y = 4.5 cars (3.5 m off its centre is out, 4.5 - 8 = -3.5): none
    assert listed(g.front) == [INF, 15.0, INF] and listed(g.rear) == [INF, 5.0, INF]
    # reversed rows: now the 15 m/s car and the y = 4.5 follower come first and win
    back = [rows[0], rows[2], rows[1], rows[4], rows[3]]
    g = lane_gaps(seen(EGO, back, valid=[False, True, True, True, True]))
    assert listed(g.ttc) == [INF, 1.5, INF]
    assert listed(g.follower[1]) == [-10.0, 4.5, 25.0, 1.0]


def test_float32_in_float32_out():
    g = lane_gaps(seen(EGO, [(20.0, 4.0, 20.0, 0.0)]))
    for a in (g.front, g.rear, g.ttc, g.leader, g.follower):
        assert a.dtype == jnp.float32
    assert g.has_leader.dtype == bool
    assert nearest_centre_gaps(seen(EGO, [(20.0, 4.0, 20.0, 0.0)])).dtype == jnp.float32


def test_unsafe_at_decision_by_hand():
    # lane 0: free (inf, inf); lane 1: (15, 3); lane 2: (15, 3), as in the straddling scene
    g = lane_gaps(seen(EGO, [(20.0, 6.1, 20.0, 0.0), (-8.0, 5.5, 25.0, 0.0)]))

    def verdict(offset, relative_to, **kw):
        return bool(unsafe_at_decision(g, offset, relative_to, **kw))

    assert verdict(-1, 1) is False  # into free lane 0
    assert verdict(+1, 1) is True  # into lane 2: the 3 m rear gap < 5
    assert verdict(0, 1) is False  # IDLE is never unsafe, even in a tight lane
    assert verdict(0, 2) is False
    assert verdict(-1, 0) is True  # off the road on the left
    assert verdict(+1, 2) is True  # off the road on the right
    assert verdict(+1, 0) is True  # from lane 0 into lane 1 (3 m)
    assert verdict(-1, 2) is True  # from lane 2 into lane 1
    assert verdict(+1, 1, min_gap=3.0) is False  # a gap equal to the threshold is safe
    assert verdict(+1, 1, min_gap=3.5) is True
    # traced offsets and lanes: every combination in one jitted vmap
    offsets, lanes = np.meshgrid([-1, 0, 1], [0, 1, 2], indexing="ij")
    f = jax.jit(jax.vmap(unsafe_at_decision, in_axes=(None, 0, 0)))
    got = f(g, jnp.asarray(offsets.ravel()), jnp.asarray(lanes.ravel()))
    expected = [True, False, True, False, False, False, True, True, True]
    assert listed(got) == expected


# --- real highway-env scenes, float64 ------------------------------------------------------

#: ``(scenario keywords, seeds, policy steps at which the scene is read, the ego's (a, delta))``
#: the paper's congested scenario, driving straight and then steering right (cars straddle
#: lines mid-manoeuvre, the ego among them), and the lighter one.
LANE_GAPS = jax.jit(lane_gaps)
NEAREST = jax.jit(nearest_centre_gaps)
UNSAFE = jax.jit(unsafe_at_decision)


def test_real_scenes_equal_the_host_exactly(scenes):
    counts = {"straddling": 0, "disagree": 0, "finite_ttc": 0, "unsafe": 0, "safe": 0}
    assert len(scenes) >= 7
    with jax.enable_x64(True):
        for n, (obs, p) in enumerate(scenes):
            assert p.vehicles.dtype == np.float64
            rows = np.asarray(p.vehicles)[np.asarray(p.valid)]
            np.testing.assert_array_equal(rows[:, :2], obs.vehicles[:, :2])  # the same cars
            g = jax.device_get(LANE_GAPS(p, obs.lane_width))
            near = np.asarray(NEAREST(p))
            for lane in range(obs.n_lanes):
                where = f"scene {n} (t={obs.time}) lane {lane}"
                h = host.lane_gaps(obs, lane)
                assert float(g.front[lane]) == h.front_gap, where
                assert float(g.rear[lane]) == h.rear_gap, where
                assert float(g.ttc[lane]) == h.ttc_front, where
                assert bool(g.has_leader[lane]) == (h.leader is not None), where
                assert bool(g.has_follower[lane]) == (h.follower is not None), where
                for mine, theirs in ((g.leader[lane], h.leader), (g.follower[lane], h.follower)):
                    expected = np.zeros(4) if theirs is None else theirs
                    np.testing.assert_array_equal(mine, expected, err_msg=where)
                assert tuple(near[lane].tolist()) == host.nearest_centre_gaps(obs, lane), where
                counts["disagree"] += tuple(near[lane]) != (h.front_gap, h.rear_gap)
                counts["finite_ttc"] += math.isfinite(h.ttc_front) and h.ttc_front > 0
            in_lanes = np.abs(obs.vehicles[:, 1, None] - obs.lane_centers) <= 3.0
            counts["straddling"] += int(np.sum(in_lanes.sum(axis=1) > 1))
            for current in range(obs.n_lanes):
                for command in Command:
                    expected = host.unsafe_at_decision(obs, command, current)
                    got = bool(UNSAFE(g, command.lane_offset, current))
                    assert got == expected, (n, current, command)
                    if command.is_lane_change:
                        counts["unsafe" if expected else "safe"] += 1
    # guards: the scenes hold what the comparison is about
    assert min(counts.values()) > 0, counts
    print(counts)


def stack(trees):
    return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


def test_jit_vmap_over_a_batch_equals_one_by_one(scenes):
    with jax.enable_x64(True):
        batch = [p for _, p in scenes[1:5]]
        offsets = jnp.asarray([-1, 1, 0, 1])
        lanes = jnp.asarray([1, 0, 2, 2])

        @jax.jit
        def together(ps, offsets, lanes):
            g = jax.vmap(lane_gaps)(ps)
            return (
                g,
                jax.vmap(nearest_centre_gaps)(ps),
                jax.vmap(unsafe_at_decision)(g, offsets, lanes),
            )

        g, near, unsafe = together(stack(batch), offsets, lanes)
        assert isinstance(g, LaneGapArrays) and g.front.shape == (4, 3)
        assert g.leader.shape == (4, 3, 4) and near.shape == (4, 3, 2)
        for i, p in enumerate(batch):
            alone = lane_gaps(p)
            for a, b in zip(g, alone, strict=True):
                assert a.dtype == b.dtype
                np.testing.assert_array_equal(a[i], b)
            np.testing.assert_array_equal(near[i], nearest_centre_gaps(p))
            assert bool(unsafe[i]) == bool(unsafe_at_decision(alone, offsets[i], lanes[i]))
