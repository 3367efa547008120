"""A constraint violation, as a feasibility check reports it (:class:`Violation`)."""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Violation:
    """The first constraint violation found by a feasibility check.

    Attributes:
      constraint: full label, ``"<primitive>/<constraint>"``, e.g. ``"pv/slot[2]"``.
      primitive: the primitive's name, e.g. ``"pv"``.
      step: horizon step ``k`` of the first violation.
      amount: by how much it is violated (``g > 0`` value, or ``|h|``), in the
        constraint's units (metres for distances).
      kind: ``"inequality"`` or ``"equality"``.
    """

    constraint: str
    primitive: str
    step: int
    amount: float
    kind: str = "inequality"

    def describe(self) -> str:
        return (
            f"{self.kind} constraint {self.constraint} violated by {self.amount:.2f} "
            f"at horizon step {self.step}"
        )
