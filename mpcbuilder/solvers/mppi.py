"""Model Predictive Path Integral control (Williams et al. 2018), jit-compiled per structure.

One step: shift the previous nominal input sequence (warm start), draw ``K`` Gaussian
perturbations, clip the perturbed sequences to U, roll every sample out through the OCP
(``lax.scan`` over the horizon, ``vmap`` over samples inside it), score it with the MPPI
cost ``Σ_k C_k`` (:meth:`mpcbuilder.OCP.mppi_costs`), and average the samples with weights
``exp(-(S - min S) / λ)``. Subtracting the minimum keeps the weights finite even when
every sample is infeasible (all costs ≥ μ): the best sample always has weight 1. ``S`` is
the rollout's cost only, as in the paper: the control-cost term ``γ λ Σ_t uᵀ Σ⁻¹ ε`` of
the MPPI literature (Williams et al.'s information-theoretic update) is left out by
default and is opt-in as ``control_cost = γ`` (:class:`MPPIParams`).

Defaults are the paper's (Section V-A): noise variances 2.0 for ``a`` and 0.01 for
``delta`` (standard deviations √2 and 0.1), μ = 100 in the :class:`Penalty`; the
temperature λ = 10 is what worked with stage costs of order 10-100
(``../shared/notes/closed_loop_findings.md``). The noise default belongs to the input
space ``("a", "delta")``: ``MPPI(noise_std=None)`` (the default) takes it from the OCP,
the paper's pair for that input space and :data:`NOISE_FRACTION` of the bounds' width
for any other (:func:`default_noise_std`).

``MPPI(iterations=n)`` runs ``n`` updates per call from the same ``x(t)``: the first
from the shifted warm start, each next one from the previous update's nominal with
fresh noise and no shift (several MPPI iterations per control period).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mpcbuilder import noise
from mpcbuilder._pytree import (
    DTYPE,
    as_float,
    convert_fields,
    is_concrete,
    is_known_zero,
    pytree_dataclass,
    static,
)
from mpcbuilder.jit_cache import StructureCache
from mpcbuilder.ocp import OCP, Penalty, Trajectory, shift
from mpcbuilder.primitive import Array
from mpcbuilder.solvers.checks import (
    DefaultParams,
    check_inputs,
    checked_x0,
    per_input_default,
    traced,
)

#: Paper's sampling standard deviations for (a, delta): sqrt of the variances 2.0, 0.01.
NOISE_STD = (math.sqrt(2.0), 0.1)
#: Default noise for input spaces other than (a, delta): this fraction of ``u_max - u_min``.
NOISE_FRACTION = 0.1


def default_noise_std(ocp: OCP) -> Array:
    """MPPI's default perturbation standard deviation per input of ``ocp``.

    The paper's ``(√2, 0.1)`` for the house input space ``("a", "delta")``, else
    :data:`NOISE_FRACTION` of each input's range ``u_max - u_min``.

    Raises:
      ValueError: the bounds are concrete and not finite (give ``noise_std`` then).
    """
    return per_input_default(ocp, "MPPI.noise_std", NOISE_STD, NOISE_FRACTION)


def _positive_scalar(owner: str, name: str, value: Any, allow_zero: bool = False) -> None:
    if not is_concrete(value):
        return
    a = np.asarray(value)
    ok = a.shape == () and np.isfinite(a) and (a >= 0 if allow_zero else a > 0)
    if not ok:
        want = "a finite scalar >= 0" if allow_zero else "a positive finite scalar"
        raise ValueError(f"{owner}.{name} must be {want}, got {a.tolist()}")


_HUGE = 3.0e38  # stands in for non-finite sample costs so weights stay finite


@pytree_dataclass
class MPPIParams:
    """MPPI's numbers (traced) and its sample count (static).

    Attributes:
      temperature: λ, default 10, must be positive.
      noise_std: per-input standard deviation of the perturbations, a scalar (for every
        input) or one per input; default ``(√2, 0.1)``, the paper's for ``(a, delta)``.
        ``None`` derives it from each OCP (:func:`default_noise_std`), which is what
        :class:`MPPI` does by default.
      penalty: how constraints enter the sample cost, default ``Penalty()`` (μ = 100).
      num_samples: K (static), default 1024.
      include_nominal: make sample 0 the unperturbed nominal sequence (static), default
        True, so the update can never be worse than keeping the warm start.
      min_ess: opt-in floor on the effective sample size, as a fraction of K (default 0:
        the fixed temperature of the paper). When positive, λ is raised per step to the
        smallest of ``λ · 2^j`` (j = 0..11) whose weights give ``ESS >= min_ess * K``.
        Why: when one cost term (a constraint penalty, say) spreads the sample costs far
        beyond λ, all weight falls on one sample, and that sample's steering noise is
        applied as it is. Averaging over a floor of samples keeps the channels the big term
        does not care about smooth. Whether the floor exists is structure (decided from
        ``min_ess != 0`` at construction), its value a traced number.
      predict: roll the new nominal out once more for its predicted trajectory and cost
        (static), default True. False returns ``trajectory=None`` and ``cost=None``, for
        callers that need only the input. The extra rollout is sequential over the
        horizon, a fixed cost per step, and a quarter of the compile time (``python -m
        benchmarks --cpus 0 --cases paper,lean``: at K = 1024 the step is 1.29x the
        fused reference's with the rollout, 1.21x without; compile 1.1 s against 0.85 s).
      iterations: MPPI updates per call at the same ``x(t)`` (static), default 1. The
        first starts from the shifted warm start; each next one from the previous
        update's nominal (no shift), with fresh noise. ``min_cost``, ``mean_cost`` and
        ``ess`` are the last update's.
      control_cost: γ of the literature's control-cost term: each sample's cost gains
        ``γ λ Σ_t u_tᵀ Σ⁻¹ ε_t`` (``u`` the nominal, ``ε`` the unclipped perturbation,
        ``Σ = diag(noise_std²)``). Default 0: the paper's update, which omits it. Whether
        the term exists is structure (from ``control_cost != 0``), its value traced.

    Raises:
      ValueError: ``temperature <= 0``, a negative or non-finite ``noise_std``,
        ``min_ess`` outside ``[0, 1]``, ``num_samples < 1`` or ``iterations < 1``.
    """

    temperature: Array = 10.0
    noise_std: Array = NOISE_STD
    penalty: Penalty = None  # type: ignore[assignment]  # Penalty() by default
    min_ess: Array = 0.0
    num_samples: int = static(1024)
    include_nominal: bool = static(True)
    predict: bool = static(True)
    ess_floor: bool | None = static(None)  # derived: is min_ess > 0 (structure, like shaping)
    iterations: int = static(1)
    control_cost: Array = 0.0
    control_costed: bool | None = static(None)  # derived: is control_cost != 0 (structure)

    def __post_init__(self) -> None:
        if self.penalty is None:
            object.__setattr__(self, "penalty", Penalty())
        if self.ess_floor is None:
            object.__setattr__(self, "ess_floor", not is_known_zero(self.min_ess))
        if self.control_costed is None:
            object.__setattr__(self, "control_costed", not is_known_zero(self.control_cost))
        fields = ("temperature", "min_ess", "control_cost")
        fields += () if self.noise_std is None else ("noise_std",)
        convert_fields(self, fields)
        for name in ("num_samples", "iterations"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"MPPIParams.{name} must be an int >= 1, got {value!r}")
        _positive_scalar("MPPIParams", "temperature", self.temperature)
        _positive_scalar("MPPIParams", "control_cost", self.control_cost, allow_zero=True)
        if is_concrete(self.min_ess):
            m = np.asarray(self.min_ess)
            if m.shape != () or not 0.0 <= m <= 1.0:
                raise ValueError(f"MPPIParams.min_ess must be in [0, 1], got {m.tolist()}")
        if is_concrete(self.noise_std):
            std = np.asarray(self.noise_std)
            if std.ndim > 1 or not np.isfinite(std).all() or (std < 0).any():
                raise ValueError(
                    "MPPIParams.noise_std must be a finite scalar or vector >= 0, "
                    f"got {std.tolist()}"
                )


class MPPIState(NamedTuple):
    """Solver state carried between control steps.

    Attributes:
      nominal: the last optimal input sequence ``û(· | t-1)``, shape ``(N, n_u)``.
      u_prev: the input applied last, ``(n_u,)`` (for rate terms at ``k = 0``).
      key: a ``threefry2x32`` PRNG key (``jax.random.key(seed)``), split inside the
        jitted step by :func:`mpcbuilder.noise.split`.
      step: number of steps taken.
    """

    nominal: Array
    u_prev: Array
    key: Array
    step: Array


class MPPIResult(NamedTuple):
    """What one MPPI step returns.

    Attributes:
      u: the input to apply now, ``û(0 | t)``.
      nominal: the new optimal sequence ``û(· | t)``.
      trajectory: the predicted rollout of ``nominal`` (states, costs, g, h); None when
        the parameters say ``predict=False``.
      cost: ``Σ_k C_k`` of ``nominal``; None when ``predict=False``.
      min_cost, mean_cost: over the K samples.
      ess: effective sample size ``1 / Σ w²`` (1 = all weight on one sample).
    """

    u: Array
    nominal: Array
    trajectory: Trajectory | None
    cost: Array | None
    min_cost: Array
    mean_cost: Array
    ess: Array


_LAMBDA_GRID = 2.0 ** np.arange(12, dtype=np.float32)  # NumPy: importing must not start JAX


def _weights(excess: Array, temperature: Array, min_ess: Array) -> Array:
    """Normalised ``exp(-excess / λ)`` with λ raised until ``ESS >= min_ess`` (see MPPIParams)."""
    lambdas = temperature * _LAMBDA_GRID  # (J,)
    w = jnp.exp(-excess[None, :] / lambdas[:, None])  # (J, K); the best sample has weight 1
    w = w / jnp.sum(w, axis=1, keepdims=True)
    ess = 1.0 / jnp.sum(w * w, axis=1)
    ok = ess >= min_ess
    j = jnp.where(jnp.any(ok), jnp.argmax(ok), lambdas.shape[0] - 1)
    return w[j]


def mppi_step(
    params: MPPIParams, ocp: OCP, state: MPPIState, x0: Mapping[str, Any]
) -> tuple[MPPIResult, MPPIState]:
    """One MPPI control step of ``params.iterations`` updates (pure; :class:`MPPI`
    jit-compiles it per structure)."""
    key, sub = noise.split(state.key)
    nominal = shift(state.nominal)
    std = params.noise_std
    if std is None:
        std = default_noise_std(ocp)
    if jnp.ndim(std) == 0:  # a scalar for every input
        std = jnp.broadcast_to(std, (nominal.shape[1],))
    new, x0, costs, best, w = _update(params, std, ocp, x0, nominal, state.u_prev, sub)
    if params.iterations > 1:
        # Further updates at the same x(t): no shift, fresh noise. A scan, not a Python
        # loop, so compile time does not grow with the iteration count.
        def again(carry, _):
            key, nominal = carry
            key, sub = noise.split(key)
            new, _, costs, best, w = _update(params, std, ocp, x0, nominal, state.u_prev, sub)
            # Only the last update's statistics are returned; the scan stacks them all.
            return (key, new), (costs, best, w)

        (key, new), (costs, best, w) = jax.lax.scan(
            again, (key, new), None, length=params.iterations - 1
        )
        costs, best, w = costs[-1], best[-1], w[-1]
    traj = cost = None
    if params.predict:
        traj = ocp.rollout(x0, new, state.u_prev)
        # The nominal's MPPI cost from its rollout (one penalty over the whole g, h per
        # stage gives the same numbers as the per-group sum), instead of rolling it out again.
        cost = jnp.sum(traj.cost) + jnp.sum(jax.vmap(params.penalty)(traj.g, traj.h))
    result = MPPIResult(
        u=new[0],
        nominal=new,
        trajectory=traj,
        cost=cost,
        min_cost=best,
        mean_cost=jnp.mean(costs),
        ess=1.0 / jnp.sum(w * w),
    )
    return result, MPPIState(new, new[0], key, state.step + 1)


def _update(params: MPPIParams, std: Array, ocp: OCP, x0, nominal: Array, u_prev: Array, sub):
    """One MPPI update of ``nominal``: ``(new, x(t) resolved, costs, min cost, weights)``."""
    n, m = nominal.shape
    k = params.num_samples
    # One (N, K) row stack of samples per input, the sample axis last (see
    # OCP.mppi_costs). The draws come from mpcbuilder.noise (Threefry unrolled), not
    # jax.random (rolled on CPU).
    z = noise.normal(sub, (n, m, k), DTYPE)
    if params.include_nominal:
        # A mask, not .at[..., 0].set: an in-place update would make XLA fuse the whole
        # noise computation into an update-slice kernel, which it does not vectorise.
        z = jnp.where(jax.lax.broadcasted_iota(jnp.int32, z.shape, 2) == 0, 0.0, z)
    rows = tuple(
        jnp.clip(nominal[:, i, None] + std[i] * z[:, i, :], ocp.u_min[i], ocp.u_max[i])
        for i in range(m)
    )
    x0 = ocp.initial_state(x0)
    costs = ocp.mppi_costs(x0, rows, u_prev, params.penalty)
    if params.control_costed:  # γ λ Σ_t uᵀ Σ⁻¹ ε with ε = std · z: Σ_i u_i · z_i / std_i
        cross = sum(nominal[:, i] @ z[:, i, :] / std[i] for i in range(m))
        costs = costs + params.control_cost * params.temperature * cross
    costs = jnp.nan_to_num(costs, nan=_HUGE, posinf=_HUGE, neginf=-_HUGE)
    best = jnp.min(costs)
    if params.ess_floor:
        w = _weights(costs - best, params.temperature, params.min_ess * k)
    else:
        w = jnp.exp(-(costs - best) / params.temperature)
        w = w / jnp.sum(w)
    # The weighted average as matrix-vector products over the very rows the rollout
    # read (XLA:CPU then reuses those buffers; a reduction recomputed the noise for itself).
    new = jnp.stack([r @ w for r in rows], axis=1)
    return new, x0, costs, best, w


class MPPI:
    """The MPPI solver: holds its parameters and a bounded cache of compiled steps.

    Args:
      num_samples: K.
      temperature: λ (positive).
      noise_std: perturbation standard deviation, a scalar for every input or one per
        input; default None: derived from each OCP (:func:`default_noise_std`, the
        paper's ``(√2, 0.1)`` for ``(a, delta)``).
      penalty: constraint penalty (default: the paper's indicator with μ = 100).
      include_nominal: keep the unperturbed warm start as sample 0.
      min_ess: opt-in ESS floor as a fraction of K (see :class:`MPPIParams`).
      predict: return the new nominal's predicted trajectory and cost (see
        :class:`MPPIParams`); False skips that rollout.
      iterations: MPPI updates per call at the same ``x(t)`` (see :class:`MPPIParams`).
      cache_size: how many OCP structures to keep compiled.
      control_cost: γ of the literature's control-cost term, default 0 (the paper's
        update; see :class:`MPPIParams`).

    Raises:
      ValueError: a parameter is out of range (see :class:`MPPIParams`).

    Example:
      >>> from mpcbuilder import OCP
      >>> from mpcbuilder.primitives import KinematicBicycle, LaneKeep, ConstantSpeed
      >>> ocp = OCP(KinematicBicycle() + LaneKeep() + ConstantSpeed(v_ref=20.0))
      >>> solver = MPPI(num_samples=256)
      >>> state = solver.init(ocp)
      >>> result, state = solver.step(ocp, state, {"x": 0., "y": 0.5, "theta": 0., "v": 25.})
      >>> result.u.shape
      (2,)
    """

    def __init__(
        self,
        num_samples: int = 1024,
        temperature: float = 10.0,
        noise_std: float | tuple[float, ...] | None = None,
        penalty: Penalty | None = None,
        include_nominal: bool = True,
        min_ess: float = 0.0,
        predict: bool = True,
        iterations: int = 1,
        cache_size: int = 32,
        control_cost: float = 0.0,
    ):
        self.params = MPPIParams(
            temperature=temperature,
            noise_std=noise_std,
            penalty=penalty if penalty is not None else Penalty(),
            num_samples=num_samples,
            include_nominal=include_nominal,
            min_ess=min_ess,
            predict=predict,
            iterations=iterations,
            control_cost=control_cost,
        )
        self._step = StructureCache(mppi_step, maxsize=cache_size, name="mppi_step")
        self._with_default_noise = DefaultParams("noise_std", default_noise_std)

    #: The pure step function, for callers that fuse it into a larger program.
    pure_step = staticmethod(mppi_step)

    @property
    def compilations(self) -> int:
        """How many times a step has been compiled (one per new structure)."""
        return self._step.compilations

    def init(self, ocp: OCP, key: int | Array = 0, u_prev: Array | None = None) -> MPPIState:
        """A zero nominal sequence for ``ocp``'s horizon and input size.

        Raises:
          ValueError: ``u_prev`` has another shape than ``(n_u,)`` or is not finite.
        """
        if isinstance(key, int):
            key = jax.random.key(key)
        n_u = ocp.n_u
        nominal = jnp.zeros((ocp.horizon, n_u), DTYPE)
        u_prev = jnp.zeros((n_u,), DTYPE) if u_prev is None else as_float(u_prev)
        check_inputs("MPPI.init", ocp, None, u_prev, device_too=True)
        return MPPIState(nominal, u_prev, key, jnp.zeros((), jnp.int32))

    def step(
        self,
        ocp: OCP,
        state: MPPIState,
        x0: Mapping[str, Any],
        params: MPPIParams | None = None,
        *,
        check: bool = True,
    ) -> tuple[MPPIResult, MPPIState]:
        """Solve ``ocp`` from ``x0`` once; returns the result and the next state.

        A change of any number (``x0``, references, vehicle states, weights, λ) reuses the
        compiled step; a new structure compiles once.

        Args:
          ocp: the OCP (an iOCP included).
          state: from :meth:`init` or the previous step.
          x0: the measured state ``x(t)``.
          params: parameters for this call instead of ``self.params``.
          check: validate ``x0``, the state's inputs and ``noise_std`` on the host first
            (a few microseconds). False skips that, for callers inside ``jit``, whose
            values are tracers anyway (tracers are never checked).

        Raises:
          ValueError: a non-finite or wrongly shaped ``x0`` value, a non-finite host
            nominal or ``u_prev``, or a ``noise_std`` of the wrong length, naming it.
          TypeError: a value of ``x0`` is not a number.
        """
        params = self.params if params is None else params
        params = self._with_default_noise(params, ocp)
        if traced(state, x0):  # called inside jit: the pure step, no nested cache
            return mppi_step(params, ocp, state, x0)
        x0 = checked_x0("MPPI", ocp, state, x0, ("noise_std", params.noise_std), check)
        return self._step(params, ocp, state, x0)
