"""jaxworld: a JAX cooperative-transport world in the spirit of TDW-MAT.

Importing the package registers the gymnasium id `jaxworld/Transport-v<world version>` (one episode,
`jaxworld.gym_env.TransportEnv`) with its vector entry point (`TransportVectorEnv`, for
`gymnasium.make_vec`). Without importing it first, name the module in the id: `gymnasium.make(
"jaxworld:jaxworld/Transport-v1")`.
"""

import gymnasium as _gymnasium

from jaxworld.types import WORLD_VERSION

ENV_ID = f"jaxworld/Transport-v{WORLD_VERSION}"

if ENV_ID not in _gymnasium.registry:
    _gymnasium.register(id=ENV_ID, entry_point="jaxworld.gym_env:TransportEnv",
                        vector_entry_point="jaxworld.gym_env:TransportVectorEnv")

__all__ = ["ENV_ID", "WORLD_VERSION"]
