"""highway-env 1.12's ``IDMVehicle`` traffic, ported exactly to JAX.

A scene is a pytree of fixed-size vehicle arrays (:class:`Scene`, the ego in slot 0) on a
straight multi-lane :class:`Road`. :func:`frame` is one highway-env frame (``road.act()``
then ``road.step(dt)``: MOBIL and its abort test, the lateral controller, IDM, the
kinematic bicycle, the collision pass), :func:`rollout` scans frames; both are pure, so
``jit`` and ``vmap`` over scenes apply. Scenes come from a real highway-env environment
(:func:`scene_from_env`: the project's seeds give the same scenes) or from
``jax.random`` with highway-env's spawn distributions (:func:`random_scene`). The ego is
driven from outside (its action, or its state); :func:`with_ego_target_speed` lets NPCs'
MOBIL see it as a car with a cruise speed instead of highway-env's quirk (issue #14).
Design and measured equivalence: ``docs/design/traffic.md``.
"""

from mpcbuilder.driving.traffic.scene import (
    Road,
    Scene,
    make_road,
    make_scene,
    replace,
    with_ego_target_speed,
)
from mpcbuilder.driving.traffic.spawn import (
    STATE_FIELDS,
    SpawnConfig,
    env_states,
    random_scene,
    scene_from_env,
)
from mpcbuilder.driving.traffic.step import DT, FrameInfo, act, frame, rollout, with_ego_state

__all__ = [
    "DT",
    "STATE_FIELDS",
    "FrameInfo",
    "Road",
    "Scene",
    "SpawnConfig",
    "act",
    "env_states",
    "frame",
    "make_road",
    "make_scene",
    "random_scene",
    "replace",
    "rollout",
    "scene_from_env",
    "with_ego_state",
    "with_ego_target_speed",
]
