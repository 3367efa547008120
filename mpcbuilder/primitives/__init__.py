"""The six primitives of the paper's Table I."""

from mpcbuilder.primitives.bicycle import KinematicBicycle
from mpcbuilder.primitives.lateral import LaneChange, LaneKeep
from mpcbuilder.primitives.longitudinal import AdaptiveCruise, ConstantSpeed
from mpcbuilder.primitives.vehicles import SurroundingVehicles

__all__ = [
    "AdaptiveCruise",
    "ConstantSpeed",
    "KinematicBicycle",
    "LaneChange",
    "LaneKeep",
    "SurroundingVehicles",
]
