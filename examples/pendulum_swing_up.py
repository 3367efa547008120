"""Swing a torque-limited pendulum up and hold it upright: an OCP with one input, not a car.

``Pendulum`` is a primitive of its own: it owns the angle ``phi`` (0 upright, ``pi``
hanging) and the angular speed ``omega``, and declares its one input ``("torque",)`` with
the motor's limit of ``±TAU_MAX``. Gravity pulls with up to ``m g l = 9.81 N m``, five times
the motor's 2 N m, so it cannot lift the mass directly: it must pump energy in a few swings
first. ``Upright`` is a cost primitive (``1 - cos phi``, speed and effort) that owns no
state; ``Pendulum() + Upright()`` is the OCP. Nothing else of the library is driving-specific
here: MPPI derives its defaults from the declared input space, and the conformance battery
checks both primitives.

The loop: MPPI plans over 1.5 s, the first torque is applied, and the "plant" (the same
model, integrated with 10 Euler substeps per control period) moves on. It prints when the
pendulum came up and how well it was held.

Run: ``python examples/pendulum_swing_up.py [--plot PATH]``.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from mpcbuilder import MPPI, OCP, Primitive, convert_fields, pytree_dataclass, static
from mpcbuilder.testing import check_primitive

DT, HORIZON = 0.05, 30
TAU_MAX = 2.0  # [N m], against m g l = 9.81 N m
HOLD_TOL = 0.2  # [rad]: "upright" means |phi| < 0.2 from then on


@pytree_dataclass
class Pendulum(Primitive):
    """A point mass ``m`` on a massless rod ``l`` with viscous friction ``b``."""

    mass: jax.Array = 1.0
    length: jax.Array = 1.0
    friction: jax.Array = 0.05
    name: str = static("pendulum")
    input_names = ("torque",)
    input_bounds = ((-TAU_MAX,), (TAU_MAX,))

    def __post_init__(self):
        convert_fields(self, ("mass", "length", "friction"))

    def state_spec(self):
        return {"phi": (), "omega": ()}

    def dynamics(self, x, u):
        ml2 = self.mass * self.length**2
        torque = u[0] - self.friction * x["omega"]
        alpha = 9.81 / self.length * jnp.sin(x["phi"]) + torque / ml2
        return {"phi": x["omega"], "omega": alpha}


@pytree_dataclass
class Upright(Primitive):
    """``J = w_phi (1 - cos phi) + w_omega omega² + w_u torque²`` (smooth, 2π-periodic)."""

    weights: jax.Array = (10.0, 0.1, 0.01)
    name: str = static("upright")
    input_names = ("torque",)

    def __post_init__(self):
        convert_fields(self, ("weights",))

    def required_states(self):
        return {"phi": (), "omega": ()}

    def cost(self, s):
        w = self.weights
        return w[0] * (1 - jnp.cos(s.x["phi"])) + w[1] * s.x["omega"] ** 2 + w[2] * s.u[0] ** 2


def wrap(phi):
    """The angle from upright in ``(-pi, pi]``."""
    return np.arctan2(np.sin(phi), np.cos(phi))


def run(seconds: float = 12.0, num_samples: int = 512, seed: int = 0, substeps: int = 10) -> dict:
    """The closed loop from hanging at rest; returns the log and the summary numbers."""
    ocp = OCP(Pendulum() + Upright(), horizon=HORIZON, dt=DT)
    solver = MPPI(num_samples=num_samples, temperature=1.0, noise_std=1.0)
    state = solver.init(ocp, key=seed)
    plant = Pendulum()
    x = {"phi": np.float32(np.pi), "omega": np.float32(0.0)}
    steps = int(round(seconds / DT))
    phis, torques = [], []
    t0 = time.perf_counter()
    for _ in range(steps):
        result, state = solver.step(ocp, state, x)
        u = result.u
        for _ in range(substeps):
            dx = plant.dynamics(x, u)
            x = {k: x[k] + dx[k] * (DT / substeps) for k in x}
        x = {k: np.float32(v) for k, v in x.items()}
        phis.append(float(x["phi"]))
        torques.append(float(u[0]))
    jax.block_until_ready(result.u)
    err = np.abs(wrap(np.array(phis)))
    t = DT * np.arange(1, steps + 1)
    out_of_tol = np.flatnonzero(err >= HOLD_TOL)
    up = 0 if out_of_tol.size == 0 else int(out_of_tol[-1]) + 1  # upright from here on
    last_s = int(round(1.0 / DT))
    return {
        "t": t,
        "phi": np.array(phis),
        "torque": np.array(torques),
        "swing_up_s": float(t[up]) if up < steps else float("inf"),
        "hold_error_last_s": float(err[-last_s:].max()),
        "max_torque": float(np.abs(torques).max()),
        "compilations": solver.compilations,
        "wall_s": time.perf_counter() - t0,
    }


def plot(r: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(2, 1, sharex=True, figsize=(6, 4))
    a.plot(r["t"], wrap(r["phi"]))
    a.axhspan(-HOLD_TOL, HOLD_TOL, color="g", alpha=0.2)
    a.set_ylabel("phi from upright [rad]")
    b.plot(r["t"], r["torque"])
    b.set(xlabel="t [s]", ylabel="torque [N m]")
    fig.savefig(path, dpi=100, bbox_inches="tight")


def main(argv: list[str] | None = None) -> dict:
    """Check both primitives, swing up, print (and optionally plot) what happened."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plot", metavar="PATH", help="write a PNG of phi and the torque")
    args = ap.parse_args(argv)
    passed = check_primitive(Pendulum()) + check_primitive(Upright(), partners=[Pendulum()])
    print(f"conformance: {len(passed)} checks passed (pendulum, upright)")
    r = run()
    print(
        f"swung up (|phi| < {HOLD_TOL} rad from then on) at t = {r['swing_up_s']:.2f} s; "
        f"max |phi| over the last second {r['hold_error_last_s']:.3f} rad; "
        f"|torque| <= {r['max_torque']:.2f} N m; {r['compilations']} compilation, "
        f"{r['wall_s']:.1f} s"
    )
    if args.plot:
        plot(r, args.plot)
        print(f"plot: {args.plot}")
    return r


if __name__ == "__main__":
    main()
