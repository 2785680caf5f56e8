"""minipusht: a pymunk Push-T environment, a scripted expert, demonstrations, closed-loop studies.

Importing the package registers the gymnasium id ``minipusht/PushT-v0`` (300-step time limit).
"""

import gymnasium

from minipusht.env import MAX_EPISODE_STEPS, PushTEnv

ENV_ID = "minipusht/PushT-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID, entry_point="minipusht.env:PushTEnv", max_episode_steps=MAX_EPISODE_STEPS
    )

__all__ = ["ENV_ID", "PushTEnv"]
