"""Running the battery: :func:`check_primitive` (every check) and :func:`run_check` (one)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from mpcbuilder.primitive import Primitive
from mpcbuilder.testing.case import Case, ConformanceError, fail, make_case
from mpcbuilder.testing.checks import CHECK_FNS, CHECKS


def _run(name: str, case: Case) -> None:
    try:
        CHECK_FNS[name](case)
    except ConformanceError:
        raise
    except Exception as e:  # a crash inside a check is a failure of that check
        raise fail(case, name, f"raised {type(e).__name__}: {e}") from e


def run_check(
    check: str,
    p: Primitive,
    x: Mapping[str, Any] | None = None,
    u: Any = None,
    u_prev: Any = None,
    **case_kwargs: Any,
) -> None:
    """Run one check of the battery on ``p`` (for ``pytest.mark.parametrize``).

    Args:
      check: one of :data:`CHECKS`.
      p, x, u, u_prev, **case_kwargs: as for :func:`check_primitive`.

    Raises:
      ConformanceError: if the check fails.

    Example:
      >>> import pytest  # doctest: +SKIP
      >>> @pytest.mark.parametrize("check", CHECKS)  # doctest: +SKIP
      ... def test_my_primitive(check):
      ...     run_check(check, MyPrimitive())
    """
    if check not in CHECK_FNS:
        raise ValueError(f"unknown check {check!r}; choose from {CHECKS}")
    _run(check, make_case(p, x, u, u_prev, **case_kwargs))


def check_primitive(
    p: Primitive,
    x: Mapping[str, Any] | None = None,
    u: Any = None,
    u_prev: Any = None,
    *,
    partners: Sequence[Primitive] | None = None,
    horizon: int = 5,
    dt: float = 0.05,
    u_min: Any = None,
    u_max: Any = None,
    checks: Sequence[str] = CHECKS,
) -> tuple[str, ...]:
    """Run the conformance battery on a primitive; raise at the first failure.

    Args:
      p: the primitive (built-in, composite, or user-written).
      x: state values to use instead of :func:`default_state`'s (partial is fine).
      u, u_prev: ``u_k`` and ``u_{k-1}`` instead of :data:`TEST_INPUT` (``_PREV``).
      partners: primitives that own the states ``p`` reads (default none: a primitive
        that reads states it does not own fails the ``compose`` check without them).
      horizon, dt: of the OCP the ``compose`` check builds and rolls out.
      u_min, u_max: that OCP's input bounds (default: declared by the model, else ``±1``
        around the test input).
      checks: which checks to run, default all of :data:`CHECKS`, in that order.

    Returns:
      The names of the checks that passed (all of ``checks``).

    Raises:
      ConformanceError: naming the failed check, the primitive, and what was wrong.

    Example:
      >>> from mpcbuilder.primitives import KinematicBicycle, LaneKeep
      >>> check_primitive(LaneKeep(y_ref=4.0), partners=[KinematicBicycle()])[:3]
      ('structure', 'pytree', 'dtypes')
    """
    unknown = [c for c in checks if c not in CHECK_FNS]
    if unknown:
        raise ValueError(f"unknown checks {unknown}; choose from {CHECKS}")
    case = make_case(
        p, x, u, u_prev, partners=partners, horizon=horizon, dt=dt, u_min=u_min, u_max=u_max
    )
    for name in checks:
        _run(name, case)
    return tuple(checks)
