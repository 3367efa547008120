"""Commands and switch statuses as integers, for the closed loop that runs in one program.

The host loop speaks :class:`~mpcbuilder.driving.commands.Command` and
:class:`~mpcbuilder.driving.feedback.SwitchStatus`; a ``lax.scan`` over an episode carries
int32 codes instead. The codes of the MPC methods' three commands are their positions in
:data:`COMMANDS`; the statuses keep the host log's codes (0 feasible, 1 assisted,
2 rejected, 3 infeasible: :class:`~mpcbuilder.driving.feedback.SwitchStatus`'s order),
so a recorded episode reads back into an :class:`~mpcbuilder.driving.envs.episode.EpisodeLog`
unchanged.
"""

from __future__ import annotations

import jax.numpy as jnp

from mpcbuilder.driving.commands import Command
from mpcbuilder.driving.feedback import SwitchStatus

__all__ = [
    "ASSISTED",
    "COMMANDS",
    "FEASIBLE",
    "IDLE",
    "INFEASIBLE",
    "LANE_LEFT",
    "LANE_RIGHT",
    "REJECTED",
    "STATUSES",
    "command_of",
    "lane_offset",
]

#: The MPC methods' commands (paper eq. 12), code = position.
COMMANDS = (Command.IDLE, Command.LANE_LEFT, Command.LANE_RIGHT)
IDLE, LANE_LEFT, LANE_RIGHT = 0, 1, 2

#: Switch statuses, code = position (the host log's ``status`` codes).
STATUSES = tuple(SwitchStatus)
FEASIBLE, ASSISTED, REJECTED, INFEASIBLE = range(len(STATUSES))


def lane_offset(code):
    """The lane offset of a command code: 0 (IDLE), -1 (LANE_LEFT), +1 (LANE_RIGHT).

    Example:
      >>> lane_offset(jnp.array([IDLE, LANE_LEFT, LANE_RIGHT])).tolist()
      [0, -1, 1]
    """
    return jnp.asarray([0, -1, 1], jnp.int32)[code]


def command_of(code: int) -> Command:
    """The :class:`Command` of a code (host side, e.g. when a record is read back).

    Example:
      >>> command_of(LANE_LEFT).value
      'LANE_LEFT'
    """
    return COMMANDS[int(code)]
