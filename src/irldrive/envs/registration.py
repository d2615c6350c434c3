"""Registration of the envs with Gymnasium.

Gymnasium 1.x no longer loads the "gymnasium.envs" entry points that packages declare (its plugin
system was removed in 1.0), so `gymnasium.make("irldrive/Highway-v0")` needs the registration to
have run: `import irldrive.envs` does it, as does the id form `"irldrive.envs:irldrive/Highway-v0"`,
with which `gymnasium.make` imports the module itself. The entry point in pyproject.toml is kept for
tools that still read it; Gymnasium 0.29 still loads it when it is imported (then the registration
runs inside the "irldrive" namespace, to the same effect).

Gymnasium versions: the single-road `HighwayEnv` works under 1.x and under 0.29 (imitation 1.0 and
Stable-Baselines3 2.2 pin 0.29: `make bench-imitation`, docs/imitation.md); the vector env needs 1.x
(its autoreset API), and under 0.29 `vector_api_error` says so.
"""

from __future__ import annotations

from importlib.metadata import version

# Not `gymnasium.registry`: Gymnasium 0.29 runs register_envs (its plugin) before it binds that name.
from gymnasium.envs.registration import register, registry

ENV_ID = "irldrive/Highway-v0"

GYMNASIUM_VERSION = version("gymnasium")
VECTOR_API = int(GYMNASIUM_VERSION.split(".")[0]) >= 1
"""This Gymnasium has the 1.x vector API (`AutoresetMode`) that `HighwayVectorEnv` is written for.
(Read from the package metadata: Gymnasium 0.29 imports this module while it is itself importing.)"""


def vector_api_error() -> ImportError:
    """The one-line error of using the vector env under a Gymnasium without the 1.x vector API."""
    return ImportError(
        f"irldrive's HighwayVectorEnv needs gymnasium>=1.0 (this is gymnasium {GYMNASIUM_VERSION}); "
        "under 0.29 use the single-road HighwayEnv (gymnasium.make('irldrive/Highway-v0'))"
    )


def register_envs() -> None:
    """Register irldrive/Highway-v0 (single env and vector entry point); safe to call repeatedly."""
    if ENV_ID in registry:
        return
    register(
        id=ENV_ID,
        entry_point="irldrive.envs.highway:HighwayEnv",
        vector_entry_point="irldrive.envs.vector:HighwayVectorEnv",
        # The env truncates its episodes itself at SimParams.max_steps (info and truncated agree
        # with the simulator); a TimeLimit wrapper would duplicate that.
        max_episode_steps=None,
    )
