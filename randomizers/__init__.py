"""Domain randomization for GraspDice-v1 (imported as ``s2r.randomizers``).

    from s2r.randomizers import load_profile
    env = gym.make("GraspDice-v1", obs_mode="rgb", randomization=load_profile("full"))
    obs, info = env.reset(seed=0); info["randomization"]   # everything sampled for this episode

Axes: texture, lighting, camera, object, dynamics (see ``axes.py``); profiles none / light / full or a file;
``ADR`` widens and narrows ranges from the policy's performance at their boundaries.
"""

from .adr import ADR
from .axes import AXES
from .core import ProfileError, Randomizer, RandomizerSet, Range, to_jsonable
from .profiles import PROFILES, load_profile, parse_axes, profile_names

__all__ = ["ADR", "AXES", "PROFILES", "ProfileError", "Randomizer", "RandomizerSet", "Range", "load_profile",
           "parse_axes", "profile_names", "to_jsonable"]
