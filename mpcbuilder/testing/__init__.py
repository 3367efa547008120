"""A conformance battery that every primitive, built-in or user-written, must pass.

Like optax's shared optimizer tests: one set of checks, run on any :class:`Primitive`.
Run all of them with :func:`check_primitive`, or one at a time with :func:`run_check`
(which is what a ``pytest.mark.parametrize("check", CHECKS)`` test wants):

* ``structure``: names and shapes are well-formed, unique, and depend on static fields
  only (the same after every number is changed);
* ``pytree``: the primitive is a registered pytree with a hashable treedef, and
  flatten/unflatten gives an equal-structure, equal-valued primitive;
* ``dtypes``: numeric leaves are strongly typed float32 arrays (a Python float leaf is
  weakly typed and gives a different jit cache key), outputs are float32;
* ``shapes``: dynamics keys are owned states with their declared shapes, the cost is a
  scalar, ``g`` has ``len(inequality_names())`` entries and ``h`` ``len(equality_names())``;
* ``finite``: every output is finite at the test stage;
* ``jit``: compiled and eager evaluation agree (and the primitive traces at all, i.e. it
  does not branch in Python on a traced number);
* ``gradients``: outputs have finite gradients in the state and inputs (the shooting
  solver differentiates through every primitive);
* ``compose``: composed with the caller's ``partners`` (none by default) it makes a
  valid :class:`~mpcbuilder.OCP` whose compiled rollout and MPPI cost have the right
  shapes and are finite. A primitive that reads states it does not own (``LaneKeep``
  reads the ego's ``y``, ``theta``, ``v``) fails it unless ``partners`` own them: the
  battery never adds a hidden model.

Nothing here assumes the highway: the input space is the one the model declares
(``input_names``; one input if nothing declares any), the bounds of the ``compose``
check are the caller's ``u_min``/``u_max``, else the model's ``input_bounds``, else a
box of ``±1`` around the test input. The test stage is built from a default state (see
:func:`default_state`) that covers every state the composite owns or reads, which the
caller may override in part; derivatives of states no part integrates are zero.

The battery's modules: :mod:`~mpcbuilder.testing.case` (the fixture a primitive is
checked on: default state, inputs and stage), :mod:`~mpcbuilder.testing.checks` (the
checks themselves) and :mod:`~mpcbuilder.testing.battery` (running them:
:func:`check_primitive`, :func:`run_check`). Everything is importable from
``mpcbuilder.testing``.
"""

from mpcbuilder.testing.battery import check_primitive, run_check
from mpcbuilder.testing.case import (
    EGO_TEST_STATE,
    FILL_VALUE,
    TEST_INPUT,
    TEST_INPUT_PREV,
    Case,
    ConformanceError,
    default_inputs,
    default_state,
    make_case,
)
from mpcbuilder.testing.checks import CHECKS

__all__ = [
    "CHECKS",
    "EGO_TEST_STATE",
    "FILL_VALUE",
    "TEST_INPUT",
    "TEST_INPUT_PREV",
    "Case",
    "ConformanceError",
    "check_primitive",
    "default_inputs",
    "default_state",
    "make_case",
    "run_check",
]
