"""Single shooting with Adam (optax): the deterministic, gradient-based solver.

The decision variable is the input sequence ``u_{0:N-1}``; the state is not a variable,
it is the Euler rollout of the OCP (:meth:`mpcbuilder.OCP.scan`), so the loss is a
differentiable function of the inputs alone. Constraints enter in their smooth penalty
form, the same one Algorithm 1 uses for the iOCP's target:

    L(u) = Σ_k [ J_k + ρ_g Σ max(0, g_k)² + ρ_h Σ h_k² ],   k = 0..N.

One control step shifts the previous solution (warm start), projects it onto U, and runs
a fixed number of Adam iterations, each followed by the projection onto the box U
(projected gradient; the box is the only hard constraint). It returns the iterate with
the lowest loss, the warm start included, so a step never makes the loss worse than
keeping the previous plan. There is no randomness: the same inputs give the same outputs.

This plays the role C/GMRES played in the original MPC Builder: a deterministic local
solver. It sees a gradient, not a feasibility indicator, so it needs penalties large
enough that a violation costs more than the task's cost gains (ρ_g = ρ_h = 1000 by
default), and it can stall in a local minimum where MPPI's samples would not.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from mpcbuilder._pytree import (
    DTYPE,
    as_float,
    convert_fields,
    is_concrete,
    pytree_dataclass,
    static,
)
from mpcbuilder.jit_cache import StructureCache
from mpcbuilder.ocp import OCP, Trajectory, shift
from mpcbuilder.primitive import Array, Stage
from mpcbuilder.solvers.checks import (
    DefaultParams,
    check_inputs,
    checked_x0,
    per_input_default,
    traced,
)

#: Default Adam step sizes for ``u = (a, delta)``. Adam's first steps move every input by
#: about the learning rate whatever the gradient's size (its moments restart at every
#: control step), so the step is given per input in its own units: 0.3 m/s² for ``a`` and
#: 0.003 rad for ``delta``. A highway lane change peaks near 0.03 rad; with 0.01 rad the
#: closed loop weaves by ~0.5 m (examples/compose_custom_ocp.py), with 0.003 it does not.
LEARNING_RATE = (0.3, 0.003)
#: Default Adam step for input spaces other than (a, delta): this fraction of each input's
#: range ``u_max - u_min`` (0.1 m/s² of highway-env's ±5 would be 0.01).
LEARNING_RATE_FRACTION = 0.01


def default_learning_rate(ocp: OCP) -> Array:
    """The shooting solver's default Adam step per input of ``ocp``.

    :data:`LEARNING_RATE` for the house input space ``("a", "delta")``, else
    :data:`LEARNING_RATE_FRACTION` of each input's range ``u_max - u_min``.

    Raises:
      ValueError: the bounds are concrete and not finite (give ``learning_rate`` then).
    """
    return per_input_default(ocp, "Shooting.learning_rate", LEARNING_RATE, LEARNING_RATE_FRACTION)


@pytree_dataclass
class ShootingParams:
    """The shooting solver's numbers (traced) and its iteration count (static).

    Attributes:
      learning_rate: Adam step size, a scalar or one per input, default ``(0.3, 0.003)``
        (the ``(a, delta)`` values); None derives it from each OCP
        (:func:`default_learning_rate`), which :class:`Shooting` does by default.
      rho_g: weight of ``Σ max(0, g)²``, default 1000.
      rho_h: weight of ``Σ h²``, default 1000.
      num_iters: Adam iterations per control step (static), default 20.

    Raises:
      ValueError: a non-positive or non-finite learning rate, negative ρ, or
        ``num_iters < 0``.
    """

    learning_rate: Array = LEARNING_RATE
    rho_g: Array = 1000.0
    rho_h: Array = 1000.0
    num_iters: int = static(20)

    def __post_init__(self) -> None:
        fields = ("rho_g", "rho_h") + (() if self.learning_rate is None else ("learning_rate",))
        convert_fields(self, fields)
        n = self.num_iters
        if not isinstance(n, int) or isinstance(n, bool) or n < 0:
            raise ValueError(f"ShootingParams.num_iters must be an int >= 0, got {n!r}")
        if is_concrete(self.learning_rate):
            lr = np.asarray(self.learning_rate)
            if lr.ndim > 1 or not np.isfinite(lr).all() or (lr <= 0).any():
                raise ValueError(
                    "ShootingParams.learning_rate must be a positive finite scalar or "
                    f"vector, got {lr.tolist()}"
                )
        for name in ("rho_g", "rho_h"):
            value = getattr(self, name)
            if is_concrete(value):
                v = np.asarray(value)
                if v.shape != () or not np.isfinite(v) or v < 0:
                    raise ValueError(
                        f"ShootingParams.{name} must be a finite scalar >= 0, got {v.tolist()}"
                    )


class ShootingState(NamedTuple):
    """Solver state carried between control steps (no PRNG key: nothing is random).

    Attributes:
      nominal: the last optimal input sequence ``û(· | t-1)``, shape ``(N, n_u)``.
      u_prev: the input applied last, ``(n_u,)`` (for rate terms at ``k = 0``).
      step: number of steps taken.
    """

    nominal: Array
    u_prev: Array
    step: Array


class ShootingResult(NamedTuple):
    """What one shooting step returns.

    Attributes:
      u: the input to apply now, ``û(0 | t)``.
      nominal: the new optimal sequence ``û(· | t)`` (the best iterate).
      trajectory: the predicted rollout of ``nominal`` (states, costs, g, h).
      cost: the OCP's own cost ``J_{0:N}`` of ``nominal``, without penalties (MPPI's
        ``cost`` is its sample cost ``Σ C_k``; compare ``trajectory`` instead).
      loss: the penalised loss ``L`` of ``nominal`` (the minimum of ``losses``).
      losses: ``L`` of every iterate, ``(num_iters + 1,)``; index 0 is the warm start.
      iterations: the number of Adam iterations run (``num_iters``).
      best_iteration: index into ``losses`` of the returned iterate (0 = warm start).
    """

    u: Array
    nominal: Array
    trajectory: Trajectory
    cost: Array
    loss: Array
    losses: Array
    iterations: Array
    best_iteration: Array


def shooting_loss(
    ocp: OCP,
    x0: Mapping[str, Any],
    us: Array,
    u_prev: Array | None = None,
    rho_g: float | Array = 1000.0,
    rho_h: float | Array = 1000.0,
) -> Array:
    """The smooth penalised cost ``Σ_k J_k + ρ_g Σ max(0, g_k)² + ρ_h Σ h_k²``, k = 0..N.

    Args:
      ocp: the OCP (any, an iOCP included).
      x0: the measured state ``x(t)``.
      us: the input sequence, ``(N, n_u)``.
      u_prev: the input applied last (rate terms at ``k = 0``); zeros if None.
      rho_g, rho_h: penalty weights of the inequality and equality constraints.

    Returns:
      A scalar float32 loss, differentiable in ``us``.

    Example:
      >>> from mpcbuilder.primitives import KinematicBicycle, LaneKeep
      >>> ocp = OCP(KinematicBicycle() + LaneKeep(), horizon=5)
      >>> x0 = {"x": 0.0, "y": 0.5, "theta": 0.0, "v": 20.0}
      >>> float(shooting_loss(ocp, x0, jnp.zeros((5, 2)))) > 0
      True
    """
    model = ocp.model

    def per_stage(s: Stage) -> Array:
        g = model.inequality(s)
        h = model.equality(s)
        return model.cost(s) + rho_g * jnp.sum(jnp.maximum(g, 0.0) ** 2) + rho_h * jnp.sum(h * h)

    return jnp.sum(ocp.scan(x0, us, u_prev, per_stage))


def shooting_step(
    params: ShootingParams, ocp: OCP, state: ShootingState, x0: Mapping[str, Any]
) -> tuple[ShootingResult, ShootingState]:
    """One control step of projected Adam (pure; :class:`Shooting` jit-compiles it)."""
    x0 = ocp.initial_state(x0)
    lo = jnp.broadcast_to(ocp.u_min, state.nominal.shape)
    hi = jnp.broadcast_to(ocp.u_max, state.nominal.shape)

    def project(us: Array) -> Array:
        return optax.projections.projection_box(us, lo, hi)

    def loss_fn(us: Array) -> Array:
        return shooting_loss(ocp, x0, us, state.u_prev, params.rho_g, params.rho_h)

    value_and_grad = jax.value_and_grad(loss_fn)
    # zero_nans: one NaN gradient (e.g. a sqrt at 0 in a user primitive) must not poison
    # the iterate; the best-iterate bookkeeping below already ignores NaN losses.
    # Adam's moments start fresh at every control step: the shifted problem is a new one,
    # and moments carried over would replay the previous step's gradients.
    lr = params.learning_rate
    if lr is None:
        lr = default_learning_rate(ocp)
    opt = optax.chain(optax.zero_nans(), optax.adam(lr))
    warm = project(shift(state.nominal))

    def keep_best(best, us, loss, i):
        best_us, best_loss, best_i = best
        # `loss < best_loss` is False for NaN, so a NaN iterate is never kept.
        better = loss < best_loss
        return (
            jnp.where(better, us, best_us),
            jnp.where(better, loss, best_loss),
            jnp.where(better, i, best_i),
        )

    def body(carry, i):
        us, opt_state, best = carry
        loss, grad = value_and_grad(us)
        best = keep_best(best, us, loss, i)
        updates, opt_state = opt.update(grad, opt_state, us)
        us = project(optax.apply_updates(us, updates))
        return (us, opt_state, best), loss

    best0 = (warm, jnp.asarray(jnp.inf, DTYPE), jnp.zeros((), jnp.int32))
    iters = jnp.arange(params.num_iters, dtype=jnp.int32)
    (us, _, best), history = jax.lax.scan(body, (warm, opt.init(warm), best0), iters)
    final_loss = loss_fn(us)
    best_us, best_loss, best_i = keep_best(best, us, final_loss, jnp.int32(params.num_iters))
    losses = jnp.concatenate([history, final_loss[None]])

    traj = ocp.rollout(x0, best_us, state.u_prev)
    result = ShootingResult(
        u=best_us[0],
        nominal=best_us,
        trajectory=traj,
        cost=traj.total_cost,
        loss=best_loss,
        losses=losses,
        iterations=jnp.asarray(params.num_iters, jnp.int32),
        best_iteration=best_i,
    )
    return result, ShootingState(best_us, best_us[0], state.step + 1)


class Shooting:
    """Single-shooting MPC with projected Adam, jit-compiled once per OCP structure.

    Same calling convention as :class:`mpcbuilder.MPPI`: ``init(ocp) -> state`` and
    ``step(ocp, state, x0) -> (result, state)``, and it solves the same OCP objects
    (iOCPs included) without change.

    Args:
      num_iters: Adam iterations per control step (static: a new value compiles once).
      learning_rate: Adam step size, a scalar for every input or one per input; default
        None: derived from each OCP (:func:`default_learning_rate`).
      rho_g, rho_h: penalty weights of ``max(0, g)²`` and ``h²``.
      cache_size: how many OCP structures to keep compiled.

    Example:
      >>> from mpcbuilder import OCP
      >>> from mpcbuilder.primitives import KinematicBicycle, LaneKeep, ConstantSpeed
      >>> ocp = OCP(KinematicBicycle() + LaneKeep() + ConstantSpeed(v_ref=20.0))
      >>> solver = Shooting(num_iters=10)
      >>> state = solver.init(ocp)
      >>> x0 = {"x": 0.0, "y": 0.5, "theta": 0.0, "v": 25.0}
      >>> result, state = solver.step(ocp, state, x0)
      >>> bool(result.loss <= result.losses[0])
      True
    """

    def __init__(
        self,
        num_iters: int = 20,
        learning_rate: float | tuple[float, ...] | None = None,
        rho_g: float = 1000.0,
        rho_h: float = 1000.0,
        cache_size: int = 32,
    ):
        self.params = ShootingParams(
            learning_rate=learning_rate, rho_g=rho_g, rho_h=rho_h, num_iters=num_iters
        )
        self._step = StructureCache(shooting_step, maxsize=cache_size, name="shooting_step")
        self._with_default_lr = DefaultParams("learning_rate", default_learning_rate)

    @property
    def compilations(self) -> int:
        """How many times a step has been compiled (one per new structure)."""
        return self._step.compilations

    #: The pure step function, for callers that fuse it into a larger program (MPCBuilder).
    pure_step = staticmethod(shooting_step)

    def init(
        self,
        ocp: OCP,
        key: Any = None,
        *,
        u_prev: Array | None = None,
        nominal: Array | None = None,
    ) -> ShootingState:
        """Initial state: a zero (or given) nominal sequence for ``ocp``'s horizon.

        Args:
          ocp: the OCP to be solved (fixes ``N`` and ``n_u``).
          key: ignored (the solver is deterministic); accepted so that ``init(ocp, key)``
            works for MPPI and shooting alike.
          u_prev: the input applied last, default zeros.
          nominal: an initial guess ``(N, n_u)``; note that ``step`` shifts it first,
            as it does every previous solution.
        """
        n_u = ocp.n_u
        if nominal is None:
            nominal = jnp.zeros((ocp.horizon, n_u), DTYPE)
        u_prev = jnp.zeros((n_u,), DTYPE) if u_prev is None else as_float(u_prev)
        nominal = as_float(nominal)
        check_inputs("Shooting.init", ocp, nominal, u_prev, device_too=True)
        return ShootingState(nominal, u_prev, jnp.zeros((), jnp.int32))

    def step(
        self,
        ocp: OCP,
        state: ShootingState,
        x0: Mapping[str, Any],
        params: ShootingParams | None = None,
        *,
        check: bool = True,
    ) -> tuple[ShootingResult, ShootingState]:
        """Solve ``ocp`` from ``x0`` once; returns the result and the next state.

        A change of any number (``x0``, references, weights, ρ, learning rate) reuses
        the compiled step; a new structure (or ``num_iters``) compiles once.

        Args:
          ocp, state, x0, params: as for :meth:`mpcbuilder.MPPI.step`.
          check: validate ``x0``, the state's inputs and ``learning_rate`` on the host
            first; False skips that (for callers inside ``jit``).

        Raises:
          ValueError: a non-finite or wrongly shaped ``x0`` value, a non-finite host
            nominal or ``u_prev``, or a ``learning_rate`` of the wrong length, naming it.
          TypeError: a value of ``x0`` is not a number.
        """
        params = self.params if params is None else params
        params = self._with_default_lr(params, ocp)
        if traced(state, x0):  # called inside jit: the pure step, no nested cache
            return shooting_step(params, ocp, state, x0)
        lr = ("learning_rate", params.learning_rate)
        x0 = checked_x0("Shooting", ocp, state, x0, lr, check)
        return self._step(params, ocp, state, x0)
