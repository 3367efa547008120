"""The intermediate OCP between two OCPs (paper Algorithm 1).

``iocp(prev, target)`` has the state ``X_A × X_B`` (two copies, rolled out under the same
input), the dynamics ``f_A × f_B``, the constraints of ``prev`` only, and the cost

    J_A(x_A) + Σ_k [ρ_g Σ max(0, g_B(x_B))² + ρ_h ||h_B(x_B)||²]   (+ J_B(x_B) if asked).

(the penalty over ``k = 0..N-1``, as in Algorithm 1; the costs over ``k = 0..N``). So it
keeps the previous task's guarantees while pulling the state towards the target's
feasible set; reverting to ``prev`` is feasible whenever the iOCP was, because the
constraints are the same.
"""

from __future__ import annotations

from collections.abc import Mapping

import jax.numpy as jnp

from mpcbuilder._pytree import DTYPE, convert_fields, pytree_dataclass, static
from mpcbuilder.ocp import OCP
from mpcbuilder.primitive import Array, Primitive, Shape, Stage, State

PREV, TARGET = "A/", "B/"


def _view(x: State, prefix: str) -> dict[str, Array]:
    n = len(prefix)
    return {k[n:]: v for k, v in x.items() if k.startswith(prefix)}


def _tag(x: State, prefix: str) -> dict[str, Array]:
    return {prefix + k: v for k, v in x.items()}


def _squared_violations(groups, w_g: Array, w_h: Array, margin: Array | None) -> Array:
    """``Σ_groups w_g Σ max(0, g + margin)² + w_h Σ h²`` (``margin`` None: none).

    Group by group (the same sums): the concatenated ``g`` of a composite batches into a
    transposing (K, n_g) copy under MPPI's vmap, and XLA:CPU then leaves the stage kernel
    unvectorised (the iOCP step took 2.8x the plain OCP's; now 1.6x).
    """
    total = jnp.zeros((), DTYPE)
    for g, h in groups:
        if g.size:
            if margin is not None:  # aim inside the feasible set
                g = g + margin
            total = total + w_g * jnp.sum(jnp.maximum(g, 0.0) ** 2)
        if h.size:
            total = total + w_h * jnp.sum(h * h)
    return total


@pytree_dataclass
class Intermediate(Primitive):
    """The iOCP's composite primitive; build it with :func:`iocp`.

    Attributes:
      prev, target: the primitives of ``O_A = O_prev`` and ``O_B = O_target``.
      rho_g, rho_h: penalty coefficients on the target's inequality / equality
        constraints, default 3 and 3 (see :func:`iocp`).
      include_target_cost: also add ``J_B`` (static), default False.
      margin_g: None (Algorithm 1) or a margin: the penalty is on ``max(0, g_B + margin)``.
      rho_prev: None (Algorithm 1) or a weight: the cost also gains
        ``rho_prev Σ max(0, g_A)² + rho_prev ||h_A||²``, the kept constraints' own
        violations, so that a sampling solver (which only penalises constraints) cannot
        trade ``O_prev``'s safety for the target's feasibility.
    """

    prev: Primitive
    target: Primitive
    rho_g: Array = 3.0
    rho_h: Array = 3.0
    include_target_cost: bool = static(False)
    margin_g: Array | None = None
    rho_prev: Array | None = None
    name: str = static("iocp")

    def __post_init__(self) -> None:
        convert_fields(self, ("rho_g", "rho_h"))
        for f in ("margin_g", "rho_prev"):
            if getattr(self, f) is not None:
                convert_fields(self, (f,))

    @property
    def input_names(self):  # type: ignore[override]
        return self.prev.input_names

    def state_spec(self) -> dict[str, Shape]:
        return {**_tag(self.prev.state_spec(), PREV), **_tag(self.target.state_spec(), TARGET)}

    def required_states(self) -> dict[str, Shape]:
        return {
            **_tag(self.prev.required_states(), PREV),
            **_tag(self.target.required_states(), TARGET),
        }

    def inequality_names(self) -> tuple[str, ...]:
        return self.prev.inequality_names()

    def equality_names(self) -> tuple[str, ...]:
        return self.prev.equality_names()

    def initial_state(self) -> dict[str, Array]:
        return {
            **_tag(self.prev.initial_state(), PREV),
            **_tag(self.target.initial_state(), TARGET),
        }

    def initial_state_from(self, x0: Mapping[str, Array]) -> dict[str, Array]:
        # Both copies start from the same measured x(t).
        return {
            **_tag(self.prev.initial_state_from(x0), PREV),
            **_tag(self.target.initial_state_from(x0), TARGET),
        }

    def dynamics(self, x: State, u: Array) -> dict[str, Array]:
        return {
            **_tag(self.prev.dynamics(_view(x, PREV), u), PREV),
            **_tag(self.target.dynamics(_view(x, TARGET), u), TARGET),
        }

    def split(self, s: Stage) -> tuple[Stage, Stage]:
        """The stage as seen by ``prev`` (copy A) and by ``target`` (copy B)."""
        a = s._replace(x=_view(s.x, PREV), dx=_view(s.dx, PREV))
        b = s._replace(x=_view(s.x, TARGET), dx=_view(s.dx, TARGET))
        return a, b

    def guard(self, s_a: Stage) -> Array:
        """``rho_prev (Σ max(0, g_A)² + ||h_A||²)``: the kept constraints as a cost too."""
        return _squared_violations(
            self.prev.constraint_groups(s_a), self.rho_prev, self.rho_prev, None
        )

    def penalty(self, s_b: Stage) -> Array:
        """``P_k = ρ_g Σ max(0, g_B)² + ρ_h ||h_B||²`` (Algorithm 1, line 7)."""
        return _squared_violations(
            self.target.constraint_groups(s_b), self.rho_g, self.rho_h, self.margin_g
        )

    def cost(self, s: Stage) -> Array:
        s_a, s_b = self.split(s)
        # Algorithm 1, line 8: the penalty is summed over k = 0..N-1, not at the terminal
        # stage. jnp.where, because a Stage passed through jit carries `terminal` traced.
        j = self.prev.cost(s_a) + jnp.where(s.terminal, 0.0, self.penalty(s_b))
        if self.rho_prev is not None:
            j = j + jnp.where(s.terminal, 0.0, self.guard(s_a))
        if self.include_target_cost:
            j = j + self.target.cost(s_b)
        return j

    def inequality(self, s: Stage) -> Array:
        return self.prev.inequality(self.split(s)[0])

    def equality(self, s: Stage) -> Array:
        return self.prev.equality(self.split(s)[0])

    def constraint_groups(self, s: Stage) -> list[tuple[Array, Array]]:
        return self.prev.constraint_groups(self.split(s)[0])


def iocp(
    prev: OCP,
    target: OCP,
    rho_g: float | Array = 3.0,
    rho_h: float | Array = 3.0,
    include_target_cost: bool = False,
    margin_g: float | Array | None = None,
    rho_prev: float | Array | None = None,
) -> OCP:
    """Build ``iOCP(O_prev, O_target)`` (Algorithm 1).

    Args:
      prev: the OCP being executed (``O_A``); its constraints are kept.
      target: the OCP commanded (``O_B``); its constraints become penalties.
      rho_g, rho_h: penalty coefficients ``ρ_g`` and ``ρ_h``, default 3. Measured with MPPI
        (K = 256, λ = 10) on a lane change whose target-lane leader is 3 m too close at
        the same speed (``tests/test_switcher.py``): ρ = 1 never opens the gap within
        n_max = 50 steps, ρ = 3 opens it in about 2 s with under 0.15 m of lateral drift,
        ρ = 10 in 1.5 s but drifting 0.7 m sideways (the penalty then dominates the
        sample costs and the lateral task is lost in the noise); ρ = 100 is worse still.
      include_target_cost: add ``J_B`` to the cost, as the paper's prose does. The default
        (False) is Algorithm 1: for a lane change the lateral costs of LK and LC have their
        minimum between the two lanes, so ``J_A + J_B`` would make the car straddle the
        lane line while the target's gap is still closed.
      margin_g: None (Algorithm 1) or a margin in the constraints' units: the penalty is
        on ``max(0, g_B + margin)``, so the iOCP aims that far inside the target's feasible
        set instead of at its boundary, where the quadratic penalty's pull vanishes.
      rho_prev: None (Algorithm 1) or a weight on ``O_prev``'s own violations as a cost
        (:class:`Intermediate`); with MPPI, whose constraints are penalties, it keeps the
        target's penalty from outweighing the constraints the iOCP promises to keep.

    Returns:
      An :class:`OCP` with ``prev``'s horizon, Δτ and input bounds. Its initial state is
      the same measured ``x(t)`` for both copies (``initial_state`` duplicates it).

    Raises:
      ValueError: if the two OCPs have different horizons.
    """
    if prev.horizon != target.horizon:
        raise ValueError(f"horizons differ: {prev.horizon} vs {target.horizon}")
    model = Intermediate(
        prev.model, target.model, rho_g, rho_h, include_target_cost, margin_g, rho_prev
    )
    return OCP(model, u_min=prev.u_min, u_max=prev.u_max, dt=prev.dt, horizon=prev.horizon)
