"""Layer 7, the Gymnasium environment (optional: ``pip install lmsel[gym]``).

Importing this module registers ``lmsel/LandmarkSelection-v0``; ``gymnasium.make`` can also
import it itself: ``gymnasium.make("lmsel.gym:lmsel/LandmarkSelection-v0", engine="c")``.
The core package never imports it, so lmsel runs and tests without gymnasium.
"""

try:
    import greenlet  # noqa: F401  (the episode inversion, lmsel.gym.episodes)
    import gymnasium
except ModuleNotFoundError as missing:  # one line saying what to install
    raise ModuleNotFoundError(
        f"lmsel.gym needs {missing.name}: pip install 'lmsel[gym]'", name=missing.name
    ) from None

from lmsel.gym.env import (
    ACCEPT,
    PURPOSES,
    REJECT,
    LandmarkSelectionEnv,
    environment_config,
    make_vector_env,
)

ENV_ID = "lmsel/LandmarkSelection-v0"

if ENV_ID not in gymnasium.registry:
    # gym.make_vec's default builds make_vector_env's strided sub-environments: its "sync"
    # and "async" modes make identical ones, which replay each other's episodes unless
    # index_stride=num_envs is passed
    gymnasium.register(
        id=ENV_ID,
        entry_point="lmsel.gym.env:LandmarkSelectionEnv",
        vector_entry_point="lmsel.gym.env:make_vector_env",
    )

__all__ = [
    "ACCEPT",
    "ENV_ID",
    "PURPOSES",
    "REJECT",
    "LandmarkSelectionEnv",
    "environment_config",
    "make_vector_env",
]
