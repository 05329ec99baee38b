"""ManiSkill tasks and agents of s2r (imported as ``s2r.tasks``): the Kinova Gen3 agent, GraspDice-v1, the expert."""

from . import shaders
from .kinova_gen3 import KinovaGen3
from .grasp_dice import GraspDiceEnv
from .expert import DiceExpert

shaders.install()  # before any camera renders: 10-12 s less per rendering process on lavapipe (tasks/shaders.py)

__all__ = ["KinovaGen3", "GraspDiceEnv", "DiceExpert"]
