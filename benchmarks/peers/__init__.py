"""Hand-written MPPI implementations of the benchmark problem, outside the library.

Each peer computes exactly the library's maths (``OCP.mppi_cost`` of
:func:`benchmarks.problem.paper_problem`), written by hand in its own framework:

* :mod:`benchmarks.peers.numpy_mppi`: NumPy, vectorised over samples;
* :mod:`benchmarks.peers.jax_fused`: JAX, hand-fused, no primitives and no composition
  (the "abstraction overhead" reference);
* :mod:`benchmarks.peers.torch_mppi`: pytorch_mppi's ``MPPI`` class with batched dynamics
  and cost, and a hand-written step under ``torch.compile``.

The maths, per sample, for stages ``k = 0..N`` (``k = N`` is the terminal stage, which
sees ``x_N`` with the last input held, so its rate terms vanish):

* kinematic bicycle, tan-free: ``t = l_r/(l_f+l_r)·sin δ / cos δ``,
  ``cos β = 1/√(1+t²)``, ``sin β = t cos β``, ``ẋ = v(cos θ cos β − sin θ sin β)``,
  ``ẏ = v(sin θ cos β + cos θ sin β)``, ``θ̇ = v sin β / l_r``, ``v̇ = a``; Euler;
* LaneChange cost ``Q_lat·((y−y_ref)², θ², θ̇², δ², δ̇²)`` and
  ``g = [y_min−y, y−y_max, δ_min−δ, δ−δ_max, d_lc−|x−(gap_x+gap_v·t)|]``;
* ConstantSpeed cost ``Q_lon·((v−v_ref)², a², ȧ²)`` and ``g = [a_min−a, a−a_max]``;
* SurroundingVehicles (ellipse, all slots active), vehicles Euler-integrated at constant
  velocity: ``g = A(1 − √((dx/A)² + (dy/B)² + 1e−12))``;
* ``C_k = J_k + μ·#{g_k > 0}``, summed over the 21 stages.

With ``KinematicBicycle(trig="polynomial")`` the JAX peer computes sin/cos the same way
(:func:`mpcbuilder.trig.sincos`); NumPy and torch keep their own, which agree to ~1e-7.

Peers take their numbers from :class:`Numbers`, read off the library's OCP object (the
primitives' fields, ``Penalty()`` and ``MPPIParams()`` defaults), so they follow the
library when a default weight is retuned; the maths itself is written out in each peer,
and :func:`numbers` refuses an OCP whose structure the peers do not implement.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from benchmarks.problem import Problem
from mpcbuilder import Penalty
from mpcbuilder.primitives import (
    ConstantSpeed,
    KinematicBicycle,
    LaneChange,
    SurroundingVehicles,
)
from mpcbuilder.solvers.mppi import MPPIParams

F32 = np.float32


@dataclasses.dataclass(frozen=True)
class Numbers:
    """Every number of the benchmark problem, float32, as a peer needs it.

    ``pv_*`` have shape ``(S,)`` (S = 0 without surrounding vehicles), ``gap_*`` ``(2,)``,
    ``q_lat`` ``(5,)`` (LaneChange's Q), ``q_lon`` ``(3,)`` (ConstantSpeed's Q).
    """

    ego0: np.ndarray  # (4,) x, y, theta, v
    pv_x: np.ndarray
    pv_y: np.ndarray
    pv_vx: np.ndarray
    pv_vy: np.ndarray
    gap_x: np.ndarray
    gap_v: np.ndarray
    horizon: int
    dt: np.float32
    y_ref: np.float32
    v_ref: np.float32
    q_lat: np.ndarray
    q_lon: np.ndarray
    y_min: np.float32
    y_max: np.float32
    delta_min: np.float32
    delta_max: np.float32
    d_lc: np.float32
    a_min: np.float32
    a_max: np.float32
    axes: np.ndarray  # (2,) ellipse semi-axes
    l_f: np.float32
    l_r: np.float32
    mu: np.float32
    u_min: np.ndarray  # (2,)
    u_max: np.ndarray
    noise_std: np.ndarray  # (2,)
    temperature: np.float32
    trig: str = "xla"  # the KinematicBicycle's sin/cos; the JAX peer follows it

    @property
    def n_slots(self) -> int:
        return int(self.pv_x.shape[0])


def _f(v) -> np.ndarray:
    return np.asarray(v, F32)


def numbers(problem: Problem) -> Numbers:
    """The :class:`Numbers` of a :func:`benchmarks.problem.paper_problem`.

    Raises:
      ValueError: if the OCP is not KBM ⊕ LaneChange ⊕ ConstantSpeed [⊕ one ellipse
        SurroundingVehicles group], with every slot active and the indicator penalty,
        which is all the peers implement.
    """
    ocp = problem.ocp
    parts = {type(p): p for p in ocp.model.parts()}
    kinds = [type(p) for p in ocp.model.parts()]
    if kinds not in (
        [KinematicBicycle, LaneChange, ConstantSpeed],
        [KinematicBicycle, LaneChange, ConstantSpeed, SurroundingVehicles],
    ):
        raise ValueError(f"peers implement KBM+LC+CS[+SV] only, got {kinds}")
    kbm, lc, cs = parts[KinematicBicycle], parts[LaneChange], parts[ConstantSpeed]
    sv = parts.get(SurroundingVehicles)
    if lc.n_gap != 2 or not np.all(np.asarray(lc.gap_active)):
        raise ValueError("peers implement LaneChange with two active gap slots")
    if sv is not None and (sv.shape != "ellipse" or not np.all(np.asarray(sv.active))):
        raise ValueError("peers implement the ellipse form with every slot active")
    pen, mppi = Penalty(), MPPIParams()
    if pen.count != "each" or float(pen.quadratic) != 0.0:
        raise ValueError("peers implement the default indicator penalty (mu * count)")
    empty = np.zeros((0,), F32)
    x0 = problem.x0
    return Numbers(
        ego0=_f([x0["x"], x0["y"], x0["theta"], x0["v"]]),
        pv_x=_f(sv.x) if sv is not None else empty,
        pv_y=_f(sv.y) if sv is not None else empty,
        pv_vx=_f(sv.vx) if sv is not None else empty,
        pv_vy=_f(sv.vy) if sv is not None else empty,
        gap_x=_f(lc.gap_x),
        gap_v=_f(lc.gap_v),
        horizon=ocp.horizon,
        dt=_f(ocp.dt)[()],
        y_ref=_f(lc.y_ref)[()],
        v_ref=_f(cs.v_ref)[()],
        q_lat=_f(lc.weights),
        q_lon=_f(cs.weights),
        y_min=_f(lc.y_min)[()],
        y_max=_f(lc.y_max)[()],
        delta_min=_f(lc.delta_min)[()],
        delta_max=_f(lc.delta_max)[()],
        d_lc=_f(lc.d_safe_lc)[()],
        a_min=_f(cs.a_min)[()],
        a_max=_f(cs.a_max)[()],
        axes=_f(sv.axes) if sv is not None else _f([1.0, 1.0]),
        l_f=_f(kbm.l_f)[()],
        l_r=_f(kbm.l_r)[()],
        mu=_f(pen.mu)[()],
        u_min=_f(ocp.u_min),
        u_max=_f(ocp.u_max),
        noise_std=_f(mppi.noise_std),
        temperature=_f(mppi.temperature)[()],
        trig=kbm.trig,
    )
