"""minipusht: a pymunk Push-T environment, a scripted expert, demonstrations, closed-loop studies.

The environment is at the top (``env``, ``expert``, ``data`` and the shipped ``data/``); the
policy library in ``policies/``; one module per study command in ``studies/``; ``report``
(result tables and figures) and ``bench`` (speed figures) beside them.

Importing the package registers the gymnasium id ``minipusht/PushT-v0`` (300-step time limit).
The policy API (imported on first use, so that the environment alone does not load torch):

    policy = minipusht.load_policy("mip", seed=0)      # shipped or cached, never trained here
    result = minipusht.evaluate(policy, episodes=100)   # result["score"], ["success"], ["steps"]
"""

import gymnasium

from minipusht.env import MAX_EPISODE_STEPS, PushTEnv

ENV_ID = "minipusht/PushT-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID, entry_point="minipusht.env:PushTEnv", max_episode_steps=MAX_EPISODE_STEPS
    )

__all__ = ["ENV_ID", "PushTEnv", "evaluate", "load_policy"]


def __getattr__(name: str):
    if name == "evaluate":
        from minipusht.policies.evaluation import evaluate

        return evaluate
    if name == "load_policy":
        from minipusht.policies.training import load_policy

        return load_policy
    raise AttributeError(f"module 'minipusht' has no attribute {name!r}")
