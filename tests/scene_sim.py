"""A tiny synthetic traffic simulator for builder tests: KBM ego, constant-velocity cars."""

from __future__ import annotations

import numpy as np

from mpcbuilder.driving.scene import Observation

LANES = np.array([0.0, 4.0, 8.0])


def kbm_step(ego: np.ndarray, u: np.ndarray, dt: float = 0.05) -> np.ndarray:
    """highway-env's slip-angle bicycle, forward Euler, in float64."""
    x, y, th, v = ego
    a, delta = u
    beta = np.arctan(0.5 * np.tan(delta))
    return np.array(
        [
            x + v * np.cos(th + beta) * dt,
            y + v * np.sin(th + beta) * dt,
            th + v * np.sin(beta) / 2.5 * dt,
            v + a * dt,
        ]
    )


class SceneSim:
    """Ego plus other vehicles moving at constant velocity."""

    def __init__(self, ego, vehicles, dt: float = 0.05):
        self.ego = np.asarray(ego, float)
        self.vehicles = np.asarray(vehicles, float).reshape(-1, 4)
        self.dt = dt
        self.t = 0.0

    def obs(self) -> Observation:
        return Observation(self.t, self.ego, self.vehicles, LANES)

    def step(self, u) -> Observation:
        self.ego = kbm_step(self.ego, np.asarray(u, float), self.dt)
        self.vehicles = (
            self.vehicles + np.c_[self.vehicles[:, 2:] * self.dt, 0 * self.vehicles[:, 2:]]
        )
        self.t += self.dt
        return self.obs()

    def min_bumper_gap(self) -> float:
        """Smallest longitudinal bumper gap to a car overlapping the ego laterally (< 2 m)."""
        if len(self.vehicles) == 0:
            return np.inf
        dy = np.abs(self.vehicles[:, 1] - self.ego[1])
        dx = np.abs(self.vehicles[:, 0] - self.ego[0]) - 5.0
        close = dy < 2.0
        return float(dx[close].min()) if close.any() else np.inf


def perceived(obs: Observation):
    """The in-graph loop's :class:`~mpcbuilder.driving.batched.Perceived` of ``obs`` (every
    row perceived, float32), for tests that give the host's scene to the program."""
    import jax.numpy as jnp

    from mpcbuilder.driving.batched import Perceived

    return Perceived(
        jnp.asarray(obs.ego, jnp.float32),
        jnp.asarray(obs.vehicles, jnp.float32),
        jnp.ones((len(obs.vehicles),), bool),
        jnp.asarray(obs.lane_centers, jnp.float32),
    )
