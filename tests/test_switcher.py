"""MPC Switcher (Algorithm 2) and MPC Builder task bookkeeping, on a synthetic scene."""

import numpy as np
import pytest

from mpcbuilder import MPPI, check_feasibility
from mpcbuilder.driving import Command, SwitchStatus
from mpcbuilder.driving.builder import MPCBuilder
from mpcbuilder.driving.tasks import Task
from mpcbuilder.switcher import Mode, switch
from tests.scene_sim import SceneSim

K = 256


@pytest.mark.parametrize(
    "feasible, n, n_max, mode, n_next",
    [
        (True, 0, 50, Mode.TARGET, 0),  # line 2-5: feasible -> target, counter reset
        (True, 17, 50, Mode.TARGET, 0),
        (False, 0, 50, Mode.IOCP, 1),  # line 8-10: iOCP, count
        (False, 49, 50, Mode.IOCP, 50),
        (False, 50, 50, Mode.PREV, 0),  # line 12-14: revert, reject, reset
        (False, 0, 0, Mode.PREV, 0),  # n_max = 0: no iOCP at all
    ],
)
def test_switch_is_algorithm_2(feasible, n, n_max, mode, n_next):
    got_mode, got_n = switch(feasible, n, n_max)
    assert int(got_mode) == mode and int(got_n) == n_next


def make_builder(n_max=50, **kw):
    return MPCBuilder(solver=MPPI(num_samples=K), n_max=n_max, **kw)


def test_feasible_lane_change_is_taken_at_once():
    sim = SceneSim([0, 4, 0, 25], [[40, 4, 25, 0]])  # target lane 0 empty
    b = make_builder()
    b.reset(sim.obs())
    u, rep = b.step(sim.obs(), Command.LANE_LEFT)
    assert rep.status is SwitchStatus.FEASIBLE
    assert rep.task == Task(Command.LANE_LEFT, 0, 1) and not rep.switching
    assert b.stats.accepted_directly == 1 and b.stats.assisted == 0
    assert b.feedback().status is SwitchStatus.FEASIBLE


def test_closed_gap_is_assisted_then_rejected_and_reverted():
    # A car exactly alongside in the target lane at the same speed: the gap cannot open
    # within n_max = 4 steps, so Algorithm 2 runs the iOCP 4 times and then rejects.
    sim = SceneSim([0, 4, 0, 25], [[0, 0, 25, 0]])
    b = make_builder(n_max=4)
    b.reset(sim.obs())
    statuses = []
    for _ in range(6):
        u, rep = b.step(sim.obs(), Command.LANE_LEFT)
        statuses.append(rep.status)
        if rep.status is SwitchStatus.ASSISTED:
            assert rep.switching and rep.violation is not None
            assert rep.violation.step == 0  # the car is alongside now
        sim.step(u)
    assert statuses[:5] == [SwitchStatus.ASSISTED] * 4 + [SwitchStatus.REJECTED]
    assert statuses[5] is SwitchStatus.FEASIBLE  # reverted: nothing pending any more
    assert b.task == Task.keep(1) and b.target == Task.keep(1)
    assert b.stats.rejected == 1 and b.stats.assisted == 0
    fb = b.feedback()
    assert fb.status is SwitchStatus.REJECTED and fb.iocp_steps == 4
    assert fb.violation.constraint.startswith(("lane_change/gap", "pv/slot"))
    # The revert is feasible: the previous task's OCP passes the check.
    prev = b.composer(b.assigner.assign(b.task, sim.obs()))
    st = b.solver_state
    x0 = dict(zip(("x", "y", "theta", "v"), sim.ego, strict=True))
    assert bool(check_feasibility(prev, x0, st.nominal, st.u_prev).feasible)
    assert abs(sim.ego[1] - 4.0) < 0.5  # it never moved into the occupied lane


@pytest.mark.parametrize("self_iocp", [True, False, "keep_lane"])
def test_a_kept_lane_turning_infeasible_is_assisted_or_solved_as_it_is(self_iocp):
    # A leader 8 m ahead, 5 m/s slower: keeping the lane fails the ACC's safety distance
    # with no switch pending. Algorithm 2 assists it with iOCP(O_LK, O_LK); without the
    # self-iOCP it is solved as it is. Neither is a request: no counts, no feedback.
    sim = SceneSim([0, 4, 0, 25], [[8, 4, 20, 0]])
    b = make_builder(self_iocp=self_iocp)
    b.reset(sim.obs())
    seen = []
    for _ in range(2):
        u, rep = b.step(sim.obs())
        assert rep.violation.constraint == "adaptive_cruise/d_safe" and not rep.switching
        seen.append((rep.status, rep.iocp_steps))
        sim.step(u)
    if self_iocp:  # "keep_lane" too: this is a kept lane
        assert seen == [(SwitchStatus.ASSISTED, 1), (SwitchStatus.ASSISTED, 2)]
    else:
        assert seen == [(SwitchStatus.INFEASIBLE, 0)] * 2
    assert b.feedback() is None and b.stats == type(b.stats)()
    assert b.task == b.target == Task.keep(1)


def test_small_gap_is_assisted_by_adjusting_speed():
    # The target-lane car is 7 m ahead (d_safe_lc = 10 m): the iOCP must slow the ego down
    # until the gap is open, then the lane change is accepted as "assisted".
    sim = SceneSim([0, 4, 0, 25], [[7, 0, 25, 0]])
    b = make_builder(n_max=50)
    b.reset(sim.obs())
    seen = []
    for _ in range(60):
        u, rep = b.step(sim.obs(), Command.LANE_LEFT)
        seen.append(rep.status)
        sim.step(u)
        if rep.status is not SwitchStatus.ASSISTED:
            break
    assert seen[0] is SwitchStatus.ASSISTED
    assert seen[-1] is SwitchStatus.FEASIBLE, seen
    assert b.stats.assisted == 1 and b.task.is_lane_change
    assert sim.ego[3] < 25.0  # speed was adjusted
    assert sim.vehicles[0, 0] - sim.ego[0] >= 10.0 - 0.5  # the gap is (about) open


def test_same_command_repeated_is_not_a_new_request():
    sim = SceneSim([0, 4, 0, 25], [])
    b = make_builder()
    b.reset(sim.obs())
    for _ in range(5):
        u, rep = b.step(sim.obs(), Command.LANE_LEFT)
        sim.step(u)
    assert b.stats.lane_change_requests == 1
    assert b.task == Task(Command.LANE_LEFT, 0, 1)  # not lane -1, not two changes


def test_refused_lane_change_off_the_road():
    sim = SceneSim([0, 0, 0, 25], [])
    b = make_builder()
    b.reset(sim.obs())
    u, rep = b.step(sim.obs(), Command.LANE_LEFT)
    assert b.task == Task.keep(0) and b.stats.refused == 1
    fb = b.feedback()
    assert fb.status is SwitchStatus.REJECTED and "no lane to the left" in fb.violation.constraint


def test_lane_change_completes_and_becomes_lane_keep():
    sim = SceneSim([0, 4, 0, 25], [])
    b = make_builder()
    b.reset(sim.obs())
    for _ in range(80):
        u, rep = b.step(sim.obs(), Command.LANE_RIGHT)
        sim.step(u)
    assert b.stats.completed == 1
    assert b.task == Task.keep(2)
    assert abs(sim.ego[1] - 8.0) < 0.5


def test_direct_mode_never_checks_or_assists():
    sim = SceneSim([0, 4, 0, 25], [[0, 0, 25, 0]])
    b = make_builder(use_switcher=False)
    b.reset(sim.obs())
    u, rep = b.step(sim.obs(), Command.LANE_LEFT)
    assert rep.status is SwitchStatus.FEASIBLE and b.task.is_lane_change
    assert b.stats.assisted == 0 and b.stats.rejected == 0


def test_numbers_never_recompile_structures_compile_once():
    rng = np.random.default_rng(0)
    sim = SceneSim([0, 4, 0, 25], [[30, 4, 22, 0], [-20, 0, 26, 0]])
    b = make_builder(share_cache=False)
    b.reset(sim.obs())
    u, _ = b.step(sim.obs())
    assert b.compilations == 1  # (LK+ACC, LK+ACC)
    for _ in range(10):  # new traffic numbers every step, same structure
        sim.vehicles = sim.vehicles + rng.normal(0, 0.5, sim.vehicles.shape) * [1, 0, 1, 0]
        u, _ = b.step(sim.obs())
        sim.step(u)
    assert b.compilations == 1
    sim.vehicles = np.zeros((0, 4))  # no leader: CS instead of ACC, a new structure
    b.step(sim.obs())
    b.step(sim.obs())
    assert b.compilations == 2


def test_warmup_compiles_every_structure_once():
    sim = SceneSim([0, 4, 0, 25], [[30, 4, 22, 0]])
    b = make_builder(share_cache=False)
    b.reset(sim.obs())
    assert b.warmup(sim.obs()) == 8  # {LK, LC}^2 pairs x {CS, ACC}
    assert b.warmup(sim.obs()) == 0
    rng = np.random.default_rng(1)
    for command in [Command.IDLE, Command.LANE_LEFT, Command.IDLE, Command.LANE_RIGHT]:
        for _ in range(5):
            sim.vehicles[:, 0] += rng.normal(0, 1.0, len(sim.vehicles))
            u, _ = b.step(sim.obs(), command)
            sim.step(u)
    assert b.compilations == 8  # nothing compiled while driving


def test_builder_runs_on_the_shooting_solver_too():
    from mpcbuilder import Shooting

    sim = SceneSim([0, 4, 0, 25], [[7, 0, 25, 0]])  # target gap closed: the iOCP is used
    b = MPCBuilder(solver=Shooting(num_iters=5), n_max=3, share_cache=False)
    b.reset(sim.obs())
    statuses = []
    for _ in range(5):
        u, rep = b.step(sim.obs(), Command.LANE_LEFT)
        statuses.append(rep.status)
        sim.step(u)
        assert np.all(np.isfinite(u))
        assert np.isnan(rep.ess)  # a solver without sample weights has no ESS
    assert statuses[:4] == [SwitchStatus.ASSISTED] * 3 + [SwitchStatus.REJECTED]


@pytest.mark.parametrize("lesser_evil", [False, True])
def test_lane_change_turning_infeasible_before_leaving_the_lane_is_aborted(lesser_evil):
    # Accepted (the fast car behind in lane 0 is 30 m back), then the car closes in at
    # 15 m/s: the lane change's own check fails while the ego is still in lane 1, so the
    # builder switches back to keeping lane 1 and tells the planner. Lane 1 is empty, so
    # going back is feasible: the lesser-evil rule aborts too and declines nothing.
    sim = SceneSim([0, 4, 0, 25], [[-30, 0, 40, 0]])
    b = make_builder(lesser_evil=lesser_evil)
    b.reset(sim.obs())
    u, rep = b.step(sim.obs(), Command.LANE_LEFT)
    assert rep.status is SwitchStatus.FEASIBLE and b.task.is_lane_change
    min_y_near = np.inf
    for _ in range(60):
        u, rep = b.step(sim.obs())
        sim.step(u)
        if abs(sim.vehicles[0, 0] - sim.ego[0]) < 10.0:
            min_y_near = min(min_y_near, sim.ego[1])
    assert b.stats.aborted == 1 and b.stats.abort_declined == 0
    assert b.task == Task.keep(1)
    assert b.feedback().status is SwitchStatus.REJECTED
    assert min_y_near > 2.5  # stayed in its lane while the car passed
    assert abs(sim.ego[1] - 4.0) < 0.5


# ----- the public Switcher on an OCP of one's own (no lanes, no commands) ---------------------
import doctest  # noqa: E402

import jax  # noqa: E402

import mpcbuilder.switcher as switcher_module  # noqa: E402
from mpcbuilder import OCP, Primitive, convert_fields, iocp, pytree_dataclass, static  # noqa: E402
from mpcbuilder.switcher import Switcher, SwitcherState  # noqa: E402

H = 10


@pytree_dataclass
class Cart(Primitive):
    """A unit mass on a line, ``u = (force,)``: go to ``goal`` with ``|v| <= v_max``."""

    goal: jax.Array = 0.0
    v_max: jax.Array = 10.0
    name: str = static("cart")
    input_names = ("force",)

    def __post_init__(self):
        convert_fields(self, ("goal", "v_max"))

    def state_spec(self):
        return {"p": (), "v": ()}

    def dynamics(self, x, u):
        return {"p": x["v"], "v": u[0]}

    def cost(self, s):
        return (s.x["p"] - self.goal) ** 2

    def inequality_names(self):
        return ("v_max",)

    def inequality(self, s):
        return jax.numpy.abs(s.x["v"])[None] - self.v_max


def cart(goal=3.0, v_max=5.0):
    return OCP(Cart(goal=goal, v_max=v_max), u_min=(-2.0,), u_max=(2.0,), dt=0.1, horizon=H)


def cart_switcher(**kw):
    kw.setdefault("n_max", 3)
    return Switcher(MPPI(num_samples=64, noise_std=(1.0,)), **kw)


X0 = {"p": 0.0, "v": 2.0}


def test_switcher_docstring_example_runs():
    assert doctest.testmod(switcher_module).failed == 0


def test_feasible_target_is_accepted_at_once_and_becomes_prev():
    sw = cart_switcher()
    state = sw.init(cart())
    res, state = sw.step(cart(), cart(goal=-1.0), state, X0)
    assert res.mode is Mode.TARGET and res.switching and res.accepted and not res.rejected
    assert res.iocp_steps == 0 and state.n_iocp == 0 and res.feasible and res.violation is None
    assert res.u.shape == (1,) and isinstance(res.u, np.ndarray)
    # No switch pending (target None or prev itself): prev is checked and solved.
    for target in (None, "prev"):
        prev = cart(goal=-1.0)
        res, state = sw.step(prev, prev if target else None, state, X0)
        assert res.mode is Mode.TARGET and not res.switching and not res.accepted


def test_infeasible_target_is_assisted_n_max_times_then_rejected():
    sw = cart_switcher(n_max=3)
    state = sw.init(cart())
    never = cart(v_max=-1.0)  # |v| <= -1: infeasible whatever the cart does
    seen = []
    for _ in range(4):
        res, state = sw.step(cart(), never, state, X0)
        seen.append((res.mode, res.iocp_steps, state.n_iocp, res.rejected))
        assert res.violation.constraint == "v_max" and res.violation.step == 0
    assert seen == [
        (Mode.IOCP, 1, 1, False),
        (Mode.IOCP, 2, 2, False),
        (Mode.IOCP, 3, 3, False),
        (Mode.PREV, 3, 0, True),  # n_max reached: prev solved, count back to 0
    ]
    res, state = sw.step(cart(), None, state, X0)  # the caller dropped the target
    assert res.mode is Mode.TARGET and not res.switching and state.n_iocp == 0


def test_without_self_iocp_an_infeasible_prev_is_solved_as_itself():
    prev = cart(v_max=1.0)  # |v| = 2 now: prev is infeasible from the first stage
    state = cart_switcher().init(cart())
    # Algorithm 2 (the default) assists prev with iOCP(prev, prev) and counts the step
    res, after = cart_switcher().step(prev, None, state, X0)
    assert res.mode is Mode.IOCP and after.n_iocp == 1 and not res.switching
    # self_iocp=False: prev itself, at once, nothing counted, nothing rejected
    sw = cart_switcher(self_iocp=False)
    res, after = sw.step(prev, None, state, X0)
    assert res.mode is Mode.PREV and after.n_iocp == 0
    assert not (res.switching or res.rejected or res.accepted or res.feasible)
    assert res.violation.constraint == "v_max"
    # ... which is the solve a baseline without a switcher makes from the same state
    direct, _ = cart_switcher(direct=True).step(prev, None, state, X0)
    np.testing.assert_allclose(res.u, direct.u, atol=1e-5)
    # a switch pending is assisted as before, and rejected after n_max steps
    never = cart(v_max=-1.0)
    modes = []
    for _ in range(4):
        res, state = sw.step(cart(), never, state, X0)
        modes.append(res.mode)
    assert modes == [Mode.IOCP] * 3 + [Mode.PREV] and res.rejected


def test_assist_prev_false_solves_an_infeasible_prev_as_itself_on_that_step_only():
    # the per-step choice for tasks of the caller's that the iOCP should not hold back:
    # a traced limit, so the same compiled step serves both
    prev = cart(v_max=1.0)
    sw = cart_switcher()
    state = sw.init(cart())
    res, after = sw.step(prev, None, state, X0, assist_prev=False)
    assert res.mode is Mode.PREV and after.n_iocp == 0 and not res.rejected
    direct, _ = cart_switcher(direct=True).step(prev, None, state, X0)
    np.testing.assert_allclose(res.u, direct.u, atol=1e-5)
    res, after = sw.step(prev, None, state, X0)  # the next step assists it again
    assert res.mode is Mode.IOCP and after.n_iocp == 1
    # a pending switch is assisted whatever assist_prev says
    res, _ = sw.step(cart(), cart(v_max=-1.0), state, X0, assist_prev=False)
    assert res.mode is Mode.IOCP and res.switching
    assert sw.compilations == 1
    with pytest.raises(ValueError, match="self_iocp=True"):
        cart_switcher(self_iocp=False).step(prev, None, state, X0, assist_prev=True)


def test_decide_without_self_iocp_reads_pending_per_episode():
    # the in-graph loop calls decide under vmap: one episode switching, one not (the
    # target's check is what decides; both OCPs here are infeasible)
    import jax.numpy as jnp

    from mpcbuilder.switch_step import decide

    prev, target = cart(v_max=1.0), cart(v_max=-1.0)
    solver_state = cart_switcher().init(cart()).solver

    def modes(self_iocp):
        def one(pending):
            return decide(prev, target, solver_state, 0, 3, X0, pending, self_iocp=self_iocp)[0]

        return jax.vmap(one)(jnp.array([True, False])).tolist()

    assert modes(True) == [Mode.IOCP, Mode.IOCP]
    assert modes(False) == [Mode.IOCP, Mode.PREV]


def test_n_max_zero_rejects_at_once_and_retarget_restarts_the_count():
    sw = cart_switcher(n_max=0)
    res, _ = sw.step(cart(), cart(v_max=-1.0), sw.init(cart()), X0)
    assert res.mode is Mode.PREV and res.rejected and res.iocp_steps == 0
    state = SwitcherState(sw.init(cart()).solver, n_iocp=2)
    assert Switcher.retarget(state).n_iocp == 0 and Switcher.retarget(state).solver is state.solver
    with pytest.raises(ValueError, match="n_max"):
        cart_switcher(n_max=-1)


def test_the_chosen_solve_is_the_one_algorithm_2_names():
    # Each branch solves what it should: the fused step's input equals a plain solver step
    # on that OCP from the same state (float tolerance: another compiled program).
    rho = (30.0, 30.0)
    sw = cart_switcher(n_max=1, rho=rho)
    solver = sw.solver
    state = sw.init(cart())
    prev, never, easy = cart(), cart(v_max=-1.0), cart(goal=-2.0)
    for target, mode, solved in [
        (never, Mode.IOCP, iocp(prev, never, *rho)),
        (never, Mode.PREV, prev),
        (easy, Mode.TARGET, easy),
    ]:
        want, _ = solver.step(solved, state.solver, X0)
        res, state = sw.step(prev, target, state, X0)
        assert res.mode is mode
        np.testing.assert_allclose(res.u, want.u, rtol=1e-5, atol=1e-6)
        # ...and reports that solve's effective sample size, not another branch's.
        np.testing.assert_allclose(float(res.ess), float(want.ess), rtol=1e-4)
        assert 1.0 <= float(res.ess) <= solver.params.num_samples


def test_one_compilation_and_one_dispatch_per_step_whatever_the_numbers():
    sw = cart_switcher(share_cache=False)
    calls = []
    fused = sw._step
    sw._step = lambda *a: calls.append(1) or fused(*a)  # count dispatches of the program
    rng = np.random.default_rng(0)
    state = sw.init(cart())
    for i in range(8):
        prev = cart(goal=rng.uniform(-3, 3), v_max=rng.uniform(1, 5))
        target = None if i % 3 == 0 else cart(goal=rng.uniform(-3, 3), v_max=rng.uniform(-1, 2))
        x0 = {"p": rng.uniform(-1, 1), "v": rng.uniform(-2, 2)}
        _, state = sw.step(prev, target, state, x0)
    assert fused.compilations == 1 and len(calls) == 8


def test_readout_sees_prev_names_in_the_iocp_and_direct_mode_never_assists():
    sw = cart_switcher(readout=lambda states: states["p"])
    state = sw.init(cart())
    res, state = sw.step(cart(), cart(v_max=-1.0), state, X0)
    assert res.mode is Mode.IOCP and np.shape(res.path) == (H + 1,)
    np.testing.assert_allclose(res.path[0], X0["p"])
    direct = cart_switcher(direct=True)
    res, _ = direct.step(cart(), cart(v_max=-1.0), direct.init(cart()), X0)
    assert res.mode is Mode.TARGET and res.accepted and not res.feasible
    assert res.violation.constraint == "v_max"
    with pytest.raises(ValueError, match="predict"):
        Switcher(MPPI(num_samples=64, predict=False), readout=lambda s: s["p"])


def test_a_growing_rho_is_rho_times_growth_to_the_iocp_count():
    """{"rho", "growth"} at count n solves the iOCP of rho * growth**n, exactly; a margin
    solves the iOCP whose penalty is on g + margin."""
    from mpcbuilder.switcher import switched_step

    sw = cart_switcher()
    state = sw.init(cart())
    prev, target = cart(), cart(v_max=-1.0)  # infeasible: the iOCP runs
    x0 = {k: np.float32(v) for k, v in X0.items()}

    # jitted: op by op, each of the ten solves traced and compiled its scans anew; jitted,
    # the solves of one set of weight keys share one program (18.7 s -> 10.6 s in the suite)
    step = jax.jit(switched_step, static_argnums=0)

    def solve(rho, n, kept=prev, **extra):
        weights = {"rho": np.float32(rho), **{k: np.float32(v) for k, v in extra.items()}}
        out = step(
            MPPI.pure_step, sw.solver.params, kept, target, weights, state.solver,
            np.int32(n), np.int32(50), x0,
        )  # fmt: skip
        assert int(out.mode) == Mode.IOCP
        return float(out.cost), np.asarray(out.u)

    grown = solve([2.0, 2.0], 4, growth=2.0)  # 2 * 2**4 = 32
    assert grown == solve([32.0, 32.0], 4)
    assert grown != solve([2.0, 2.0], 4)  # the growth changes the problem
    assert solve([2.0, 2.0], 0, growth=2.0) == solve([2.0, 2.0], 0)  # growth**0 = 1
    assert solve([2.0, 2.0], 0, margin=0.0) == solve([2.0, 2.0], 0)  # g + 0 = g
    # the cart's v_max = -1 is violated by |v| + 1 >= 1: a margin of 0.5 adds to every
    # penalised entry, so the penalty (and the cost of the same samples) grows
    assert solve([2.0, 2.0], 0, margin=0.5)[0] > solve([2.0, 2.0], 0)[0]
    # the guard prices O_prev's own violations: none when O_prev holds (|v| = 2 <= 5), and
    # more cost when it does not (v_max = 1.5 < |v| = 2)
    assert solve([2.0, 2.0], 0, guard=3.0) == solve([2.0, 2.0], 0, guard=0.0)
    tight = cart(v_max=1.5)
    assert solve([2.0, 2.0], 0, tight, guard=3.0)[0] > solve([2.0, 2.0], 0, tight)[0]


def test_switcher_options_of_the_iocp_are_checked_and_compile_apart():
    with pytest.raises(ValueError, match="rho_growth"):
        cart_switcher(rho_growth=0.0)
    with pytest.raises(ValueError, match="rho must be"):
        cart_switcher(rho=(1.0, -1.0))
    with pytest.raises(ValueError, match="iocp_margin"):
        cart_switcher(iocp_margin=-1.0)
    with pytest.raises(ValueError, match="iocp_guard"):
        cart_switcher(iocp_guard=float("nan"))
    plain, with_jb = cart_switcher(), cart_switcher(include_target_cost=True)
    outs = []
    for sw in (plain, with_jb):
        state = sw.init(cart())
        res, _ = sw.step(cart(), cart(goal=-2.0, v_max=-1.0), state, X0)
        assert res.mode is Mode.IOCP
        outs.append(float(res.cost))
    assert outs[0] != outs[1]  # J_B is in the second iOCP's cost


# ----- the lesser-evil rule (beyond Algorithm 2) ----------------------------------------------
def test_excess_is_the_sum_of_squared_worst_violations_over_the_checked_steps():
    # zero force from v = 2: |v| - v_max = 2 - 1 = 1 at every step; checked: k = 0..H-2
    feas = check_feasibility(cart(v_max=1.0), X0, np.zeros((H, 1)))
    assert float(feas.excess) == pytest.approx(9 * 1.0**2)
    feas = check_feasibility(cart(v_max=1.5), X0, np.zeros((H, 1)))
    assert float(feas.excess) == pytest.approx(9 * 0.5**2)
    assert float(check_feasibility(cart(), X0, np.zeros((H, 1))).excess) == 0.0
    nan = check_feasibility(cart(), {"p": 0.0, "v": float("nan")}, np.zeros((H, 1)))
    assert float(nan.excess) == np.inf


@pytest.mark.parametrize(
    "feasible, lesser, n, mode, n_next",
    [
        (False, True, 10, Mode.TARGET, 0),  # the lesser evil is taken like a feasible one
        (False, False, 10, Mode.IOCP, 11),
        (False, True, 50, Mode.TARGET, 0),
        (True, False, 3, Mode.TARGET, 0),
    ],
)
def test_switch_takes_the_lesser_evil(feasible, lesser, n, mode, n_next):
    got_mode, got_n = switch(feasible, n, 50, lesser)
    assert int(got_mode) == mode and int(got_n) == n_next


def test_lesser_evil_takes_a_less_infeasible_target_when_prev_is_infeasible():
    worse_prev, better = cart(v_max=1.0), cart(v_max=1.5)  # |v| = 2 breaks both
    for rule, expected in ((False, Mode.IOCP), (True, Mode.TARGET)):
        sw = cart_switcher(lesser_evil=rule)
        res, state = sw.step(worse_prev, better, sw.init(cart()), X0)
        assert res.mode is expected and not res.feasible
        assert res.lesser_evil is rule and res.accepted is rule
        assert state.n_iocp == (0 if rule else 1)
    sw = cart_switcher(lesser_evil=True)
    # as infeasible as prev (its own goal, the same violations): no worse, so taken
    res, _ = sw.step(worse_prev, cart(goal=-1.0, v_max=1.0), sw.init(cart()), X0)
    assert res.mode is Mode.TARGET and res.lesser_evil
    # a more infeasible target, or an infeasible one from a feasible prev: the iOCP as usual
    for prev, target in ((better, worse_prev), (cart(), better)):
        res, _ = sw.step(prev, target, sw.init(cart()), X0)
        assert res.mode is Mode.IOCP and not res.lesser_evil
    # no switch pending: Algorithm 2 as it is, iOCP(prev, prev)
    res, _ = sw.step(worse_prev, None, sw.init(cart()), X0)
    assert res.mode is Mode.IOCP and not res.lesser_evil
    # direct mode never reports it, whatever it solves
    direct = cart_switcher(direct=True, lesser_evil=True)
    res, _ = direct.step(worse_prev, better, direct.init(cart()), X0)
    assert res.mode is Mode.TARGET and not res.lesser_evil


def test_a_plan_solved_now_is_checked_from_its_first_input():
    # v(k+1) = v(k) + dt u(k), dt = 0.1, from v = 2 with |v| <= 2.1: the plan pushes at
    # k = 3 only, so v(4) = 2.2 is its first violation (by 0.1). The same array given as
    # the previous step's plan is shifted by one: there the push is at k = 2, v(3) = 2.2.
    from mpcbuilder.trajectory import as_previous_inputs

    plan = np.zeros((H, 1), np.float32)
    plan[3] = 2.0
    ocp = cart(v_max=2.1)
    now = check_feasibility(ocp, X0, as_previous_inputs(plan))
    assert int(now.step) == 4 and float(now.amount) == pytest.approx(0.1, abs=1e-5)
    before = check_feasibility(ocp, X0, plan)
    assert int(before.step) == 3
