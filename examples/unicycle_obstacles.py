"""A unicycle threads the gap between two circular obstacles: three primitives of your own.

``Unicycle`` owns the pose ``(x, y, theta)`` and declares its inputs ``("v", "omega")``
with their bounds; ``Goal`` is a cost (distance to the goal, effort); ``Obstacles`` adds one
inequality ``g_i = r_i + margin - |p - c_i| <= 0`` per circle, with the centres and radii
as traced numbers (moving an obstacle does not recompile). ``Unicycle() + Goal() +
Obstacles()`` is the OCP. The straight line from the start to the goal runs through the
upper obstacle; the gap below it is 0.4 m wide.

The script first solves the OCP open-loop from the start with MPPI (several updates at the
same state) and with the shooting solver (projected Adam on the penalised cost), and
prints both plans' costs and constraint residuals. Then it drives the closed loop with
MPPI (the plant is the same unicycle with 10 Euler substeps per control period) and
prints the distance to the goal and the clearance to the true circles, checked at every
substep.

Run: ``python examples/unicycle_obstacles.py [--plot PATH]``.
"""

from __future__ import annotations

import argparse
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
from mpcbuilder.testing import check_primitive

DT, HORIZON = 0.1, 30
START, GOAL = (0.0, 0.0, 0.0), (4.0, 0.0)
CENTRES, RADII = ((2.0, 0.35), (2.0, -1.05)), (0.5, 0.5)  # gap: -0.55 < y < -0.15 at x = 2
INPUT_NAMES = ("v", "omega")


@pytree_dataclass
class Unicycle(Primitive):
    """``x' = v cos theta``, ``y' = v sin theta``, ``theta' = omega``."""

    name: str = static("unicycle")
    input_names = INPUT_NAMES
    input_bounds = ((-0.5, -2.0), (1.5, 2.0))

    def state_spec(self):
        return {"x": (), "y": (), "theta": ()}

    def dynamics(self, x, u):
        th = x["theta"]
        return {"x": u[0] * jnp.cos(th), "y": u[0] * jnp.sin(th), "theta": u[1]}


@pytree_dataclass
class Goal(Primitive):
    """``J = w_p |p - goal|² + w_u |u|²``, ten times ``w_p`` at the terminal stage."""

    goal: jax.Array = GOAL
    weights: jax.Array = (1.0, 0.05)
    name: str = static("goal")
    input_names = INPUT_NAMES

    def __post_init__(self):
        convert_fields(self, ("goal", "weights"))

    def required_states(self):
        return {"x": (), "y": ()}

    def cost(self, s):
        d2 = (s.x["x"] - self.goal[0]) ** 2 + (s.x["y"] - self.goal[1]) ** 2
        w_p = jnp.where(s.terminal, 10.0, 1.0) * self.weights[0]
        return w_p * d2 + self.weights[1] * jnp.sum(s.u**2)


@pytree_dataclass
class Obstacles(Primitive):
    """``g_i = r_i + margin - |p - c_i| <= 0``: outside every circle, with a margin."""

    centres: jax.Array = CENTRES
    radii: jax.Array = RADII
    margin: jax.Array = 0.05
    name: str = static("obstacles")

    def __post_init__(self):
        convert_fields(self, ("centres", "radii", "margin"))

    def required_states(self):
        return {"x": (), "y": ()}

    def inequality_names(self):  # the number of circles is the leaves' shape: structure
        return tuple(f"circle[{i}]" for i in range(np.shape(self.radii)[0]))

    def inequality(self, s):
        p = jnp.stack([s.x["x"], s.x["y"]])
        return self.radii + self.margin - jnp.linalg.norm(p - self.centres, axis=-1)


def build_ocp() -> OCP:
    return OCP(Unicycle() + Goal() + Obstacles(), horizon=HORIZON, dt=DT)


def make_mppi(num_samples: int, iterations: int = 1) -> MPPI:
    # μ = 1000: entering a circle must cost more than any detour saves (stage costs ~16).
    penalty = Penalty(mu=1000.0, quadratic=100.0)
    return MPPI(num_samples, 1.0, noise_std=(0.5, 1.0), penalty=penalty, iterations=iterations)


def clearance(xy: np.ndarray) -> np.ndarray:
    """Distance of each point ``(.., 2)`` to the nearest true circle (< 0: inside)."""
    d = np.linalg.norm(xy[..., None, :] - np.asarray(CENTRES), axis=-1) - np.asarray(RADII)
    return d.min(axis=-1)


def open_loop(num_samples: int, seed: int, mppi_iters: int = 30, shooting_iters: int = 300):
    """Both solvers' plans from the start; cost ``J`` and worst ``g`` of each."""
    ocp, x0 = build_ocp(), dict(zip(("x", "y", "theta"), START, strict=True))
    out = {}
    for name, solver in {
        "mppi": make_mppi(num_samples, iterations=mppi_iters),
        "shooting": Shooting(num_iters=shooting_iters, learning_rate=0.05),
    }.items():
        result, _ = solver.step(ocp, solver.init(ocp, seed), x0)
        traj = ocp.rollout(x0, result.nominal)
        xy = np.stack([traj.states["x"], traj.states["y"]], axis=-1)
        out[name] = {
            "cost": float(traj.total_cost),
            "max_g": float(traj.g.max()),
            "clearance": float(clearance(xy).min()),
        }
    return out


def run(seconds: float = 8.0, num_samples: int = 512, seed: int = 0, substeps: int = 10):
    """The MPPI closed loop from the start; returns the path and the summary numbers."""
    ocp, solver, plant = build_ocp(), make_mppi(num_samples), Unicycle()
    state = solver.init(ocp, key=seed)
    x = dict(zip(("x", "y", "theta"), (np.float32(v) for v in START), strict=True))
    path = [(x["x"], x["y"])]
    t0 = time.perf_counter()
    for _ in range(int(round(seconds / DT))):
        result, state = solver.step(ocp, state, x)
        for _ in range(substeps):
            dx = plant.dynamics(x, result.u)
            x = {k: np.float32(x[k] + dx[k] * (DT / substeps)) for k in x}
            path.append((x["x"], x["y"]))
    path = np.array(path)
    dist = np.linalg.norm(path - np.asarray(GOAL), axis=-1)
    return {
        "path": path,
        "goal_distance": float(dist[-1]),
        "reached_s": round(float(np.argmax(dist < 0.3)) * DT / substeps, 2)
        if dist.min() < 0.3
        else None,
        "min_clearance": float(clearance(path).min()),
        "compilations": solver.compilations,
        "wall_s": time.perf_counter() - t0,
        "open_loop": open_loop(num_samples, seed),
    }


def plot(r: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3))
    for c, rad in zip(CENTRES, RADII, strict=True):
        ax.add_patch(plt.Circle(c, rad, color="0.6"))
    ax.plot(*r["path"].T, label="MPPI closed loop")
    ax.plot(*GOAL, "g*", ms=12)
    ax.set_aspect("equal")
    ax.legend()
    fig.savefig(path, dpi=100, bbox_inches="tight")


def main(argv: list[str] | None = None) -> dict:
    """Check the primitives, solve open- and closed-loop, print (and optionally plot)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plot", metavar="PATH", help="write a PNG of the path")
    args = ap.parse_args(argv)
    uni = [Unicycle()]
    n = len(check_primitive(Unicycle()) + check_primitive(Goal(), partners=uni))
    n += len(check_primitive(Obstacles(), partners=uni))
    print(f"conformance: {n} checks passed (unicycle, goal, obstacles)")
    r = run()
    for name, p in r["open_loop"].items():
        print(
            f"open-loop plan, {name:>8}: J = {p['cost']:7.2f}, max g = {p['max_g']:+.3f} "
            f"(margin 0.05 m), clearance {p['clearance']:.3f} m"
        )
    print(
        f"closed loop: {r['goal_distance']:.3f} m from the goal at the end (within 0.3 m "
        f"at t = {r['reached_s']} s); min clearance to the circles {r['min_clearance']:.3f} m; "
        f"{r['compilations']} compilation, {r['wall_s']:.1f} s"
    )
    if args.plot:
        plot(r, args.plot)
        print(f"plot: {args.plot}")
    return r


if __name__ == "__main__":
    main()
