"""How MPPI turns constraints into cost: the :class:`Penalty` of paper eq. (14).

``C_k = J_k + μ (1[g_k > 0] + 1[h_k ≠ 0])``, counted per entry or per vector, with an
opt-in quadratic shaping term; :meth:`mpcbuilder.OCP.mppi_stage_cost` adds it to ``J_k``.
"""

from __future__ import annotations

from typing import Literal

import jax.numpy as jnp

from mpcbuilder._pytree import DTYPE, convert_fields, is_known_zero, pytree_dataclass, static
from mpcbuilder.primitive import Array, Primitive, Stage


@pytree_dataclass
class Penalty:
    """How MPPI turns constraints into cost (paper eq. 14), plus an opt-in shaping term.

    ``C_k = J_k + μ (n_g,k + n_h,k) + quadratic * (Σ max(0, g)^2 + Σ h^2)`` where, with
    ``count="each"`` (default), ``n_g,k`` is the *number* of violated entries of the
    vector ``g_k`` (and ``n_h,k`` of entries with ``|h| > h_tol``); with ``count="any"``
    the whole vector counts once, i.e. the indicator of "some entry is violated"; with
    ``count="primitive"`` each leaf primitive's constraints count once (Table I's form:
    one indicator per primitive). Counting each entry keeps a gradient of sorts when
    several constraints are violated at once.

    Attributes:
      mu: indicator weight μ, default 100 (the paper's value).
      quadratic: weight of the smooth shaping term, default 0 (the paper's form). The
        highway loop uses a small positive value: with indicators only, every sample pays
        the same μ once a violation is unavoidable and MPPI has no direction. Whether the
        term exists is structure (decided at construction from ``quadratic != 0``); its
        weight is a traced number, so 1.0 → 2.0 does not recompile, 0 → 1.0 does.
      h_tol: tolerance of the equality indicator, default 1e-3.
      count: ``"each"``, ``"primitive"`` or ``"any"`` (static).
    """

    mu: Array = 100.0
    quadratic: Array = 0.0
    h_tol: Array = 1e-3
    count: Literal["each", "primitive", "any"] = static("each")
    shaped: bool | None = static(None)

    def __post_init__(self) -> None:
        if self.count not in ("each", "primitive", "any"):
            raise ValueError(f"count must be 'each', 'primitive' or 'any', got {self.count!r}")
        if self.shaped is None:
            object.__setattr__(self, "shaped", not is_known_zero(self.quadratic))
        convert_fields(self, ("mu", "quadratic", "h_tol"))

    def __call__(self, g: Array, h: Array) -> Array:
        """The penalty of one constraint group (vectors ``g`` and ``h``)."""
        g_viol = (g > 0).astype(DTYPE)
        h_viol = (jnp.abs(h) > self.h_tol).astype(DTYPE)
        if self.count in ("any", "primitive"):  # one indicator per vector given
            n = jnp.max(g_viol, initial=0.0) + jnp.max(h_viol, initial=0.0)
        else:
            n = jnp.sum(g_viol) + jnp.sum(h_viol)
        out = self.mu * n
        if self.shaped:
            out = out + self.quadratic * (jnp.sum(jnp.maximum(g, 0.0) ** 2) + jnp.sum(h * h))
        return out

    def of(self, model: Primitive, s: Stage) -> Array:
        """The penalty of ``model`` at stage ``s``, summed over its constraint groups."""
        if self.count == "any":  # one indicator over the whole vector
            return self(model.inequality(s), model.equality(s))
        total = jnp.zeros((), DTYPE)
        for g, h in model.constraint_groups(s):
            if g.size or h.size:
                total = total + self(g, h)
        return total
