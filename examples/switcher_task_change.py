"""Change tasks on an OCP of your own with the public MPC Switcher (paper Algorithm 2).

A point mass in the plane (``u`` = acceleration) hurries to goal A in the left room at up
to 3 m/s. Then it is told to go to goal B in the right room, through a 0.6 m door in the
wall at ``x = 0``, at most 1 m/s. Moving at 2 m/s, task B is infeasible at once, so the
switcher runs the iOCP (A's cost and constraints, B's violated limit as a penalty) until
the mass is slow enough, and then switches. Later it is told to dock at a point back in
the left room, within 0.3 m, now: impossible within ``n_max`` steps, so the switcher
rejects it and the mass stays on task B. Both OCPs are rebuilt from the current numbers
every step, as the switcher expects.

Run: ``python examples/switcher_task_change.py``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mpcbuilder import MPPI, OCP, Primitive, convert_fields, pytree_dataclass, static
from mpcbuilder.switcher import Mode, Switcher

DT, HORIZON = 0.1, 15
GOAL_A, GOAL_B, DOCK = (-1.5, 0.2), (2.0, 0.0), (-2.0, -1.5)
DOOR, WALL = 0.3, 0.1  # half-widths of the door (in y) and of the wall (in x) [m]


@pytree_dataclass
class PointMass(Primitive):
    """``p, v`` in the plane; goes to ``goal`` with ``|v| <= v_max``, through the door,
    and (if ``dock_r > 0``) within ``dock_r`` of ``dock``."""

    goal: jax.Array = (0.0, 0.0)
    v_max: jax.Array = 3.0
    dock: jax.Array = (0.0, 0.0)
    dock_r: jax.Array = 1e3
    name: str = static("mass")
    input_names = ("ax", "ay")

    def __post_init__(self):
        convert_fields(self, ("goal", "v_max", "dock", "dock_r"))

    def state_spec(self):
        return {"p": (2,), "v": (2,)}

    def dynamics(self, x, u):
        return {"p": x["v"], "v": u}

    def cost(self, s):
        p, v = s.x["p"], s.x["v"]
        return 10.0 * jnp.sum((p - self.goal) ** 2) + jnp.sum(v**2) + 0.01 * jnp.sum(s.u**2)

    def inequality_names(self):
        return ("speed", "wall", "dock")

    def inequality(self, s):
        p, v = s.x["p"], s.x["v"]
        in_wall = jnp.minimum(WALL - jnp.abs(p[0]), jnp.abs(p[1]) - DOOR)  # > 0: in the wall
        off_dock = jnp.linalg.norm(p - self.dock) - self.dock_r
        return jnp.stack([jnp.linalg.norm(v) - self.v_max, in_wall, off_dock])


def task(name: str) -> OCP:
    """The OCP of a task; built anew every step (here the numbers are constants)."""
    mass = {
        "A": PointMass(goal=GOAL_A, v_max=3.0),
        "B": PointMass(goal=GOAL_B, v_max=1.0),
        "dock": PointMass(goal=DOCK, v_max=3.0, dock=DOCK, dock_r=0.3),
    }[name]
    return OCP(mass, u_min=(-3.0, -3.0), u_max=(3.0, 3.0), dt=DT, horizon=HORIZON)


def main(num_samples: int = 256, steps: int = 90, dock_at: int = 60, verbose: bool = True):
    """Run the scenario; returns what happened, for the test and the printout."""
    switcher = Switcher(MPPI(num_samples=num_samples, noise_std=(1.0, 1.0)), 10, (30.0, 30.0))
    prev, target = "A", "B"  # task B is asked for at the first step
    state = switcher.init(task(prev))
    p, v = np.array([-3.0, 0.2]), np.array([2.0, 0.0])
    log = {"modes": [], "events": [], "p": [], "speed": []}
    for t in range(steps):
        if t == dock_at:
            target = "dock"
        x0 = {"p": p, "v": v}
        res, state = switcher.step(task(prev), task(target) if target else None, state, x0)
        if res.accepted or res.rejected:
            word = "accepted" if res.accepted else "rejected"
            log["events"].append((t, target, word, res.iocp_steps))
            prev, target = (target if res.accepted else prev), None
        v = v + DT * res.u
        p = p + DT * v  # the model's Euler step, with the updated speed as in the OCP
        log["modes"].append(res.mode.name)
        log["p"].append(p.copy())
        log["speed"].append(float(np.linalg.norm(v)))
    pos = np.asarray(log["p"])
    log.update(
        task=prev,
        compilations=switcher.compilations,
        in_wall=float(np.max(np.minimum(WALL - np.abs(pos[:, 0]), np.abs(pos[:, 1]) - DOOR))),
        distance_to_b=float(np.linalg.norm(pos[dock_at - 1] - GOAL_B)),
    )
    if verbose:
        for t, name, word, n in log["events"]:
            print(f"step {t:3d}: task {name!r} {word} after {n} iOCP steps")
        iocp = log["modes"].count(Mode.IOCP.name)
        print(f"{iocp} iOCP steps in all; executing task {prev!r}; {log['compilations']} compile")
        print(f"distance to goal B before the dock request: {log['distance_to_b']:.2f} m")
        print(f"deepest point inside the wall: {log['in_wall']:.2f} m (<= 0: never entered)")
    return log


if __name__ == "__main__":
    main()
