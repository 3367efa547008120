"""The benchmark problem: the paper's OCP in a congested highway scene, built once.

KinematicBicycle ⊕ LaneChange ⊕ ConstantSpeed ⊕ SurroundingVehicles(6 slots, all active),
N = 20, Δτ = 0.05 s, from a fixed ``x0``: the ego in lane 0 (y = 0) at 25 m/s, changing to
lane 1 (y = 4) between a leader and a follower, with two more cars in its own lane and two
in lane 2. Every number is a default of the library except the scene itself, so the peers
in :mod:`benchmarks.peers` can hard-code the same defaults and must agree with it.

The ego starts at ``x = 0`` on purpose: positions stay within ~±50 m, so float32 rounding
in the rollout is ~1e-6 m and the indicator penalties (μ·1[g > 0]) of two implementations
that round differently do not flip on the same noise.

Example:
  >>> p = paper_problem()
  >>> p.ocp.horizon, p.scene.n
  (20, 6)
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mpcbuilder import OCP, iocp
from mpcbuilder.ocp import U_MAX, U_MIN
from mpcbuilder.primitives import (
    ConstantSpeed,
    KinematicBicycle,
    LaneChange,
    LaneKeep,
    SurroundingVehicles,
)
from mpcbuilder.solvers.mppi import NOISE_STD

#: The paper's horizon and step (Section V-A).
HORIZON, DT = 20, 0.05
#: MPPI's temperature λ and noise standard deviations (variances 2.0 and 0.01).
TEMPERATURE = 10.0
NOISE_SIGMA = tuple(float(s) for s in NOISE_STD)
#: Ego start ``(x, y, theta, v)``: lane 0, heading along the road, 25 m/s.
EGO_X0 = (0.0, 0.0, 0.0, 25.0)
#: Target lane centre and reference speed.
Y_TARGET, V_REF = 4.0, 25.0
LANE_CENTRES = (0.0, 4.0, 8.0)

# The congested six-car scene, (x, y, vx, vy) per car, centre to centre relative to the
# ego at the origin. Slots 2 and 3 are the target lane's leader and follower, which
# LaneChange's two gap slots also watch (so they are constrained twice, as in the paper).
_SIX = np.array(
    [
        [12.0, 0.0, 22.0, 0.0],  # own lane, leader, slower: the reason to change lanes
        [-16.0, 0.1, 26.0, 0.0],  # own lane, follower, closing
        [13.0, 4.0, 24.0, 0.0],  # target lane, leader
        [-12.0, 3.9, 26.5, 0.0],  # target lane, follower, closing
        [5.0, 8.0, 23.0, -0.3],  # lane 2, alongside-ahead, drifting towards lane 1
        [-22.0, 8.1, 25.0, 0.0],  # lane 2, behind
    ],
    dtype=np.float32,
)
_GAP_SLOTS = (2, 3)


@dataclasses.dataclass(frozen=True)
class Scene:
    """Surrounding vehicles as plain float32 arrays, shape ``(n,)`` each, all active."""

    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray

    @property
    def n(self) -> int:
        return int(self.x.shape[0])

    def active(self) -> np.ndarray:
        return np.ones((self.n,), bool)


def make_scene(n_slots: int = 6) -> Scene:
    """A deterministic congested scene with ``n_slots`` active cars.

    ``n_slots = 6`` is the hand-made scene above; other counts take its first cars and,
    beyond six, add cars in the three lanes every ~12 m ahead and behind, alternating
    sides, the way a dense jam looks. Cars never sit on the ego's start position.
    """
    if n_slots <= 6:
        cars = _SIX[:n_slots]
    else:
        extra = []
        for i in range(n_slots - 6):
            lane = LANE_CENTRES[i % 3]
            ring = 1 + i // 6
            side = 1.0 if (i // 3) % 2 == 0 else -1.0
            x = side * (30.0 + 12.0 * ring + 2.0 * (i % 3))
            extra.append([x, lane + 0.05 * ((i % 5) - 2), 22.0 + (i % 7), 0.0])
        cars = np.concatenate([_SIX, np.asarray(extra, np.float32)])
    cars = np.asarray(cars, np.float32).reshape(n_slots, 4)
    return Scene(*(np.ascontiguousarray(cars[:, j]) for j in range(4)))


@dataclasses.dataclass(frozen=True)
class Problem:
    """An OCP plus the raw numbers a hand-written peer needs to rebuild it.

    Attributes:
      ocp: the composed library OCP.
      x0: the measured ego state, ``{"x", "y", "theta", "v"}`` as float32 scalars.
      scene: the surrounding vehicles (SurroundingVehicles slots).
      gap_x, gap_v: LaneChange's target-lane gap vehicles, shape ``(2,)``.
      horizon, dt: N and Δτ.
    """

    ocp: OCP
    x0: dict
    scene: Scene
    gap_x: np.ndarray
    gap_v: np.ndarray
    horizon: int
    dt: float


def ego_x0() -> dict:
    """The fixed ego start as a dict of float32 NumPy scalars."""
    return {k: np.float32(v) for k, v in zip(("x", "y", "theta", "v"), EGO_X0, strict=True)}


def _vehicles(scene: Scene, heading: str | None = None) -> SurroundingVehicles:
    return SurroundingVehicles(
        x=scene.x,
        y=scene.y,
        vx=scene.vx,
        vy=scene.vy,
        active=scene.active(),
        n_slots=scene.n,
        heading=heading,
    )


def _gap() -> tuple[np.ndarray, np.ndarray]:
    idx = list(_GAP_SLOTS)
    return _SIX[idx, 0].copy(), _SIX[idx, 2].copy()


def paper_problem(
    horizon: int = HORIZON,
    n_slots: int = 6,
    scene: Scene | None = None,
    trig: str = "xla",
    heading: str | None = None,
) -> Problem:
    """KBM ⊕ LaneChange ⊕ ConstantSpeed ⊕ SurroundingVehicles(n_slots), all defaults.

    ``n_slots = 0`` leaves the SurroundingVehicles primitive out (a zero-slot group has
    nothing to compute), which is what a user with no traffic would compose. ``scene``
    replaces :func:`make_scene`'s cars (its size then sets the slot count). ``trig`` is
    the KinematicBicycle's (``"polynomial"`` is the opt-in fast sin/cos); ``heading`` the
    SurroundingVehicles' (``"theta"``: the keep-out region of turned bodies).
    """
    scene = make_scene(n_slots) if scene is None else scene
    n_slots = scene.n
    gap_x, gap_v = _gap()
    lane_change = LaneChange(
        y_ref=Y_TARGET, gap_x=gap_x, gap_v=gap_v, gap_active=np.ones((2,), bool)
    )
    parts = [KinematicBicycle(trig=trig), lane_change, ConstantSpeed(v_ref=V_REF)]
    if n_slots > 0:
        parts.append(_vehicles(scene, heading))
    ocp = OCP(parts, u_min=U_MIN, u_max=U_MAX, dt=DT, horizon=horizon)
    return Problem(ocp, ego_x0(), scene, gap_x, gap_v, horizon, DT)


def paper_iocp(horizon: int = HORIZON) -> OCP:
    """iOCP(LaneKeep → LaneChange), both with ConstantSpeed and the six-car scene."""
    p = paper_problem(horizon)
    vehicles = _vehicles(p.scene)
    prev = OCP(
        [KinematicBicycle(), LaneKeep(y_ref=0.0), ConstantSpeed(v_ref=V_REF), vehicles],
        dt=DT,
        horizon=horizon,
    )
    return iocp(prev, p.ocp)


def perturbed(problem: Problem, *, seed: int, num: int, nominal_scale: float = 0.0) -> np.ndarray:
    """``num`` input sequences ``(num, N, 2)`` drawn like MPPI's samples, clipped to U.

    ``nominal_scale`` adds a smooth non-zero nominal (a gentle left steer and a little
    throttle) so the rate terms at ``k = 0`` and the terminal hold are exercised.
    """
    rng = np.random.default_rng(seed)
    n = problem.horizon
    eps = rng.standard_normal((num, n, 2)).astype(np.float32) * np.float32(NOISE_SIGMA)
    k = np.arange(n, dtype=np.float32)[:, None]
    nominal = nominal_scale * np.concatenate(
        [0.5 * np.sin(k / 5.0), 0.02 * np.cos(k / 7.0)], axis=1
    ).astype(np.float32)
    lo, hi = np.asarray(U_MIN, np.float32), np.asarray(U_MAX, np.float32)
    return np.clip(nominal[None] + eps, lo, hi).astype(np.float32)


def varied_problem(rng: np.random.Generator, n_slots: int = 6) -> tuple[Problem, dict]:
    """The paper's OCP with *every* number redrawn: the recompilation loop's input.

    The ego start, every vehicle, the gap vehicles, both references and both weight
    vectors change; the structure (which primitives, ``n_slots``, N) does not, so a
    solver must reuse its compiled step. Returns the problem and the new ``x0``.
    """
    base = make_scene(n_slots)
    jitter = lambda a, s: (a + rng.normal(0.0, s, a.shape)).astype(np.float32)  # noqa: E731
    scene = Scene(
        jitter(base.x, 2.0), jitter(base.y, 0.2), jitter(base.vx, 1.0), jitter(base.vy, 0.05)
    )
    gap_x, gap_v = _gap()
    lane_change = LaneChange(
        y_ref=float(rng.choice(LANE_CENTRES)),
        gap_x=jitter(gap_x, 2.0),
        gap_v=jitter(gap_v, 1.0),
        gap_active=np.ones((2,), bool),
        weights=rng.uniform(0.5, 2.0, 5) * np.asarray(LaneChange().weights),
    )
    speed = ConstantSpeed(
        v_ref=float(rng.uniform(20.0, 30.0)),
        weights=rng.uniform(0.5, 2.0, 3) * np.asarray(ConstantSpeed().weights),
    )
    parts = [KinematicBicycle(), lane_change, speed]
    if n_slots > 0:
        parts.append(_vehicles(scene))
    ocp = OCP(parts, u_min=U_MIN, u_max=U_MAX, dt=DT, horizon=HORIZON)
    x0 = {
        "x": np.float32(rng.normal(0.0, 1.0)),
        "y": np.float32(rng.normal(0.0, 0.3)),
        "theta": np.float32(rng.normal(0.0, 0.02)),
        "v": np.float32(rng.uniform(20.0, 30.0)),
    }
    return Problem(ocp, x0, scene, lane_change.gap_x, lane_change.gap_v, HORIZON, DT), x0
