"""Write a primitive of your own, compose it with the built-ins, and solve it two ways.

The new primitive is a speed-limit zone (not in the paper): on ``x_start <= x <= x_end``
the ego must drive at most ``v_max``. It owns no state, reads ``x`` and ``v``, and adds one
inequality. Composed with ``+`` (the paper's ⊕) with the ego model, lane keeping and a
constant-speed task at 25 m/s, it gives an OCP that neither built-in primitive can express:
cruise, slow down *before* the zone, hold the limit through it, speed up after.

The script runs the primitive through the conformance battery, then drives a short closed
loop with MPPI and with the shooting solver (the ego is Euler-simulated with the same
kinematic bicycle), and prints the speeds before, in and after the zone.

Run: ``python examples/compose_custom_ocp.py``.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from mpcbuilder import (
    MPPI,
    OCP,
    Penalty,
    Primitive,
    Shooting,
    convert_fields,
    pytree_dataclass,
    static,
)
from mpcbuilder.primitives import ConstantSpeed, KinematicBicycle, LaneKeep
from mpcbuilder.testing import check_primitive


# ----- the new primitive, in 21 lines ----------------------------------------------------
@pytree_dataclass
class SpeedLimitZone(Primitive):
    """``g = v - v_max`` while ``x_start <= x <= x_end`` (elsewhere ``g = -1``, satisfied)."""

    x_start: jax.Array = 60.0
    x_end: jax.Array = 120.0
    v_max: jax.Array = 15.0
    name: str = static("speed_zone")

    def __post_init__(self) -> None:
        convert_fields(self, ("x_start", "x_end", "v_max"))  # numbers are float32 leaves

    def required_states(self):
        return {"x": (), "v": ()}

    def inequality_names(self):
        return ("v_max",)

    def inequality(self, s):
        inside = (s.x["x"] >= self.x_start) & (s.x["x"] <= self.x_end)
        return jnp.where(inside, s.x["v"] - self.v_max, -1.0)[None]


# ----- the closed loop -------------------------------------------------------------------
ZONE = (100.0, 160.0)
V_MAX, V_CRUISE = 15.0, 25.0
# The zone needs foresight: braking 10 m/s at ~4 m/s^2 takes 2.5 s, so the horizon is 2 s
# (N = 20, dt = 0.1) instead of the paper's 1 s (dt = 0.05).
HORIZON, DT = 20, 0.1
STEPS = 110  # 11 s: cruise, brake, through the zone, and out of it


def build_ocp() -> OCP:
    """The composed OCP: ego ⊕ lane keeping ⊕ constant speed ⊕ the new zone."""
    zone = SpeedLimitZone(x_start=ZONE[0], x_end=ZONE[1], v_max=V_MAX)
    # y weighted 10 instead of 1: over a 2 s horizon MPPI's steering noise otherwise
    # buys speed-cost savings with lateral drift.
    lane = LaneKeep(y_ref=0.0, weights=(10.0, 5.0, 1.0, 5.0, 0.1))
    model = KinematicBicycle() + lane + ConstantSpeed(v_ref=V_CRUISE) + zone
    return OCP(model, horizon=HORIZON, dt=DT)


def make_solvers() -> dict:
    """Both solvers, tuned for this OCP's cost scale (stage costs up to ~10^3)."""
    mppi = MPPI(
        num_samples=512,
        temperature=100.0,  # λ of the order of the spread of sample costs, not 10
        noise_std=(1.4, 0.03),  # the paper's 0.1 rad is per 0.05 s step; ours are 0.1 s
        penalty=Penalty(mu=1000.0, quadratic=10.0),  # a violation must cost more than 100
    )
    return {"mppi": mppi, "shooting": Shooting(num_iters=20)}


def closed_loop(solver, ocp: OCP, x0: dict[str, float], steps: int = STEPS) -> dict:
    """Solve, apply ``u_0``, Euler-step the ego with the same bicycle model, repeat."""
    ego = KinematicBicycle()
    x = {k: jnp.float32(v) for k, v in x0.items()}
    state = solver.init(ocp)
    log = {"x": [], "y": [], "v": [], "g": []}
    result, state = solver.step(ocp, state, x)  # compile once, outside the timing
    state = solver.init(ocp)
    t0 = time.perf_counter()
    for _ in range(steps):
        result, state = solver.step(ocp, state, x)
        dx = ego.dynamics(x, result.u)
        x = {k: x[k] + dx[k] * DT for k in x}
        for k in ("x", "y", "v"):
            log[k].append(float(x[k]))
        log["g"].append(np.asarray(result.trajectory.g[0]))  # constraints at the state now
    jax.block_until_ready(result.u)
    ms = (time.perf_counter() - t0) / steps * 1e3
    xs, ys, vs = (np.array(log[k]) for k in ("x", "y", "v"))
    inside = (xs >= ZONE[0]) & (xs <= ZONE[1])
    g = np.stack(log["g"])  # (steps, n_g)
    worst = int(np.argmax(g.max(axis=0)))
    return {
        "ms_per_step": ms,
        "compilations": solver.compilations,
        "v_before": float(vs[xs < ZONE[0] - 60.0].mean()),  # cruising, before braking
        "v_entry": float(vs[inside][0]),
        "v_max_in_zone": float(vs[inside].max()),
        "v_end": float(vs[-1]),
        "x_end": float(xs[-1]),
        "max_abs_y": float(np.abs(ys).max()),
        "max_violation": float(g.max()),
        "worst_constraint": ocp.inequality_names()[worst],
    }


def main(steps: int = STEPS, verbose: bool = True) -> dict[str, dict]:
    """Check the primitive, run both solvers, print and return what happened."""
    t0 = time.perf_counter()
    # The zone reads x and v, which the bicycle owns: the battery composes it with one.
    checks = check_primitive(SpeedLimitZone(), partners=[KinematicBicycle()])
    if verbose:
        print(f"conformance: {', '.join(checks)} passed ({time.perf_counter() - t0:.1f} s)")
    ocp = build_ocp()
    x0 = {"x": 0.0, "y": 0.5, "theta": 0.0, "v": V_CRUISE}
    solvers = make_solvers()
    out = {}
    for name, solver in solvers.items():
        t1 = time.perf_counter()
        r = closed_loop(solver, ocp, x0, steps)
        r["wall_s"] = time.perf_counter() - t1
        out[name] = r
        if verbose:
            print(
                f"{name:>8}: v before zone {r['v_before']:.1f} m/s, at entry "
                f"{r['v_entry']:.1f}, max in zone {r['v_max_in_zone']:.2f} (limit {V_MAX}), "
                f"at the end {r['v_end']:.1f} (x = {r['x_end']:.0f} m); |y| <= "
                f"{r['max_abs_y']:.2f} m; max g over the loop {r['max_violation']:+.2f} "
                f"({r['worst_constraint']}); "
                f"{r['ms_per_step']:.1f} ms/step, {r['compilations']} compilation, "
                f"{r['wall_s']:.1f} s"
            )
    if verbose:
        print(f"total {time.perf_counter() - t0:.1f} s")
    return out


if __name__ == "__main__":
    main()
