"""The force/motion task as a Gymnasium environment (the ``gym`` extra).

``import mobman_pin.gym`` registers :data:`ENV_ID` (``"mobman/ForceMotion-v0"``): the paper's
task (scenario ``"paper"``), and through its ``scenario=`` option any scenario::

    import gymnasium as gym
    import mobman_pin.gym  # registers mobman/ForceMotion-v0

    env = gym.make("mobman/ForceMotion-v0")                       # the paper's task
    env = gym.make("mobman/ForceMotion-v0", scenario="ur5", action="voltage")
    envs = gym.make_vec("mobman/ForceMotion-v0", num_envs=4, vectorization_mode="async")

``gym.make("mobman_pin.gym:mobman/ForceMotion-v0")`` imports this module itself (Gymnasium
imports the module named before the colon). Gymnasium 1.x no longer loads environments from
package entry points, so the registration is the import. The environment is
:class:`~mobman_pin.gym.env.ForceMotionEnv` (its actions, observation, reward and episodes
are documented there); :mod:`mobman_pin.gym.residual` holds the residual policy and its
CMA-ES search of ``examples/residual_cma.py``.

Without the extra, importing this module raises
:class:`~mobman_pin.exceptions.MissingExtraError` naming ``pip install 'mobman-pin[gym]'``.
"""

from __future__ import annotations

from mobman_pin.extras import require

require("gym", "gymnasium", what="mobman_pin.gym")

from mobman_pin.gym.env import (  # noqa: E402  (after the extra's check)
    ACTIONS,
    FALLBACK_CURRENT,
    FALLBACK_VOLTAGE,
    ForceMotionEnv,
    ObservationLayout,
    RewardWeights,
)

__all__ = ["ACTIONS", "ENV_ID", "FALLBACK_CURRENT", "FALLBACK_VOLTAGE", "ForceMotionEnv",
           "ObservationLayout", "RewardWeights", "register_envs"]

ENV_ID = "mobman/ForceMotion-v0"
"""The registered id of the force/motion task (default scenario: the paper's)."""


def register_envs() -> None:
    """Register :data:`ENV_ID` with Gymnasium (done on import; a second call does nothing).

    The id's default keyword arguments are ``scenario="paper"``; every option of
    :class:`~mobman_pin.gym.env.ForceMotionEnv` can be passed to ``gymnasium.make``. No
    ``max_episode_steps``: the environment truncates itself at the scenario's duration.
    """
    import gymnasium

    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(id=ENV_ID, entry_point="mobman_pin.gym.env:ForceMotionEnv",
                       kwargs={"scenario": "paper"}, nondeterministic=False)


register_envs()
