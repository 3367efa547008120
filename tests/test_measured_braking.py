"""The ACC's leader at its measured braking (``predict_leader_braking``), by hand.

The observation carries each vehicle's acceleration (``Observation.accelerations``, the
batched ``Perceived.accelerations``); with the option on, both assigners give the ego
lane's leader ``a_lead = min(0, a)``, and the experiment's ``measured_braking`` condition
turns it on with ``braking_leader``'s settings. Host against JAX on real highway-env
scenes: ``tests/batched/test_batched_assign.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

jax = pytest.importorskip("jax")
import jax.numpy as jnp  # noqa: E402

from mpcbuilder.driving import Composer, HighwayAssigner  # noqa: E402
from mpcbuilder.driving.batched import templates  # noqa: E402
from mpcbuilder.driving.batched.assign import longitudinal  # noqa: E402
from mpcbuilder.driving.batched.observe import Perceived  # noqa: E402
from mpcbuilder.driving.scene import Observation  # noqa: E402
from mpcbuilder.primitives import AdaptiveCruise  # noqa: E402

LANES = np.array([0.0, 4.0, 8.0])
EGO = np.array([0.0, 4.0, 0.0, 25.0])
# lane 1: a car 30 m ahead (the leader), one 45 m ahead, one behind; lane 2: one ahead
CARS = np.array(
    [[45.0, 4.0, 20.0, 0.0], [30.0, 4.3, 22.0, 0.0], [-9.0, 4.0, 26.0, 0.0], [12.0, 8.0, 24.0, 0.0]]
)


def observation(accelerations) -> Observation:
    return Observation(0.0, EGO, CARS, LANES, accelerations=accelerations)


def test_observation_validates_its_accelerations():
    with pytest.raises(ValueError, match=r"one entry per vehicle, shape \(4,\)"):
        observation([0.0, 1.0])
    with pytest.raises(ValueError, match=r"Observation.accelerations\[2\] is not finite"):
        observation([0.0, 1.0, np.nan, 0.0])
    obs = observation([1.0, -3.0, 0.5, -6.0])
    assert obs.leader_acceleration(1) == -3.0  # row 1, the 30 m car, not row 0 at 45 m
    assert obs.leader_acceleration(2) == -6.0 and obs.leader_acceleration(0) is None
    with pytest.raises(ValueError, match="carries no accelerations"):
        observation(None).leader_acceleration(1)


@pytest.mark.parametrize("a, want", [(-3.0, -3.0), (2.0, 0.0), (0.0, 0.0)])
def test_the_host_assigner_trusts_only_braking(a, want):
    obs = observation([1.0, a, 0.5, -6.0])
    acc = HighwayAssigner(predict_leader_braking=True).longitudinal(obs)
    assert isinstance(acc, AdaptiveCruise)
    assert (float(acc.x_lead), float(acc.v_lead), float(acc.a_lead)) == (30.0, 22.0, want)
    # off (the default): the template's constant-speed leader, whatever was measured
    assert float(HighwayAssigner().longitudinal(obs).a_lead) == 0.0


def test_the_host_assigner_refuses_an_observation_without_accelerations():
    with pytest.raises(ValueError, match="carries no accelerations"):
        HighwayAssigner(predict_leader_braking=True).longitudinal(observation(None))
    # without a leader in reach there is nothing to predict: constant speed, no error
    far = Observation(0.0, EGO, CARS[3:], LANES)
    assert not isinstance(
        HighwayAssigner(predict_leader_braking=True).longitudinal(far), AdaptiveCruise
    )


def perceived(accelerations) -> Perceived:
    acc = None if accelerations is None else jnp.asarray(accelerations)
    return Perceived(
        jnp.asarray(EGO), jnp.asarray(CARS), jnp.ones(4, bool), jnp.asarray(LANES), acc
    )


@pytest.mark.parametrize("a, want", [(-3.0, -3.0), (2.0, 0.0)])
def test_the_batched_assigner_trusts_only_braking(a, want):
    t = templates(HighwayAssigner(predict_leader_braking=True), Composer())
    lon = longitudinal(perceived([1.0, a, 0.5, -6.0]), t)
    assert int(lon.index) == 1 and float(lon.options[1].a_lead) == want
    off = longitudinal(perceived([1.0, a, 0.5, -6.0]), templates(HighwayAssigner(), Composer()))
    assert float(off.options[1].a_lead) == 0.0
    with pytest.raises(ValueError, match="needs Perceived.accelerations"):
        longitudinal(perceived(None), t)


def test_a_new_measured_braking_does_not_recompile():
    t = templates(HighwayAssigner(predict_leader_braking=True), Composer())
    traces = []

    def a_lead(p):
        traces.append(1)
        return longitudinal(p, t).options[1].a_lead

    f = jax.jit(a_lead)
    got = [float(f(perceived([0.0, a, 0.0, 0.0]))) for a in (-1.0, -4.5, 3.0)]
    assert got == [-1.0, -4.5, 0.0] and len(traces) == 1


def test_the_braking_ess_condition_reaches_both_mpc_methods():
    from benchmarks import paper_table
    from benchmarks.experiment.conditions import CONDITIONS, episode_specs
    from benchmarks.experiment.factories import make_builder

    for s in episode_specs([CONDITIONS["braking_ess"]], [100]):
        assert s.builder["min_ess"] == 0.05 and s.builder["leader_decel"] == 4.0
        b = make_builder(s)
        assert float(b.solver.params.min_ess) == pytest.approx(0.05) and b.solver.params.ess_floor
        assert b.assigner.engage_at_safe_distance and not b.assigner.predict_leader_braking
    args = paper_table.parse_args(["--braking-ess"])
    assert [c.name for c in paper_table.conditions_for(args)] == ["main", "braking_ess"]


def test_the_measured_braking_condition_reaches_both_mpc_methods():
    from benchmarks import paper_table
    from benchmarks.experiment.conditions import CONDITIONS, episode_specs
    from benchmarks.experiment.factories import make_builder
    from benchmarks.experiment.options_report import option_conditions

    main = {s.method: s for s in episode_specs([CONDITIONS["main"]], [100])}
    specs = episode_specs([CONDITIONS["measured_braking"]], [100])
    assert [s.method for s in specs] == ["mpcbuilder", "direct"]
    for s in specs:
        assert s.builder["predict_leader_braking"] is True and s.key != main[s.method].key
        assert "predict_leader_braking" not in main[s.method].builder  # old rows keep keys
        a = make_builder(s).assigner
        assert a.predict_leader_braking and a.engage_at_safe_distance
        assert float(a.adaptive_cruise.leader_decel) == 4.0
    assert not make_builder(main["mpcbuilder"]).assigner.predict_leader_braking
    both = [CONDITIONS[c] for c in ("main", "measured_braking")]
    assert [c.name for c in option_conditions(both)] == ["measured_braking"]
    args = paper_table.parse_args(["--measured-braking"])
    assert [c.name for c in paper_table.conditions_for(args)] == ["main", "measured_braking"]
