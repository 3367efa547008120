"""The gymnasium id of the paper's scenario, registered on import of the package.

Registration happens when :mod:`mpcbuilder.driving.envs` is imported, not through a
packaging entry point: gymnasium 1.x dropped its ``gymnasium.envs`` entry-point plugins, so
an import is how a third-party id gets into the registry (highway-env registers its own ids
the same way). The entry point is a string, so registering imports neither highway-env
nor the simulation code; without gymnasium installed it does nothing.

    >>> import gymnasium
    >>> import mpcbuilder.driving.envs
    >>> gymnasium.spec(ENV_ID).entry_point
    'mpcbuilder.driving.envs.highway_gym:TrafficAroundEgoEnv'
"""

from __future__ import annotations

import importlib.util

__all__ = ["ENV_ID", "register"]

#: The paper's congested three-lane highway (:class:`~.highway_gym.TrafficAroundEgoEnv`).
ENV_ID = "mpcbuilder/highway-congested-v0"


def register() -> bool:
    """Register :data:`ENV_ID` with gymnasium, once.

    Returns:
      Whether the id is registered (False when gymnasium is not installed).
    """
    if importlib.util.find_spec("gymnasium") is None:
        return False
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID,
            entry_point="mpcbuilder.driving.envs.highway_gym:TrafficAroundEgoEnv",
            # No max_episode_steps: the env truncates itself after HighwayConfig.n_steps
            # policy steps, which depends on the scenario (1000 continuous, 50 discrete).
        )
    return True
