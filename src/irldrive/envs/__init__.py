"""Gymnasium faces of the simulator: `HighwayEnv` (one road), `HighwayVectorEnv` (a jitted batch).

Importing this package registers `irldrive/Highway-v0`, so that after `import irldrive.envs`,
`gymnasium.make("irldrive/Highway-v0")` and `gymnasium.make_vec("irldrive/Highway-v0", num_envs=n)`
work (Gymnasium 1.x loads no plugins by itself; see `registration`). Under Gymnasium 0.29 the package
and `HighwayEnv` work as well, and `HighwayVectorEnv` raises an ImportError naming the version it needs.
"""

from typing import Any

from irldrive.envs.highway import HighwayEnv
from irldrive.envs.registration import ENV_ID, VECTOR_API, register_envs

if VECTOR_API:
    from irldrive.envs.vector import HighwayVectorEnv
else:

    def __getattr__(name: str) -> Any:
        if name == "HighwayVectorEnv":
            from irldrive.envs.vector import HighwayVectorEnv  # raises the ImportError naming the version

            return HighwayVectorEnv
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


register_envs()

__all__ = ["ENV_ID", "HighwayEnv", "HighwayVectorEnv", "register_envs"]
