"""jaxworld: a JAX cooperative-transport world in the spirit of TDW-MAT."""

import gymnasium as _gymnasium

from jaxworld.types import WORLD_VERSION

if f"jaxworld/Transport-v{WORLD_VERSION}" not in _gymnasium.registry:
    _gymnasium.register(id=f"jaxworld/Transport-v{WORLD_VERSION}", entry_point="jaxworld.gym_env:TransportEnv")

__all__ = ["WORLD_VERSION"]
