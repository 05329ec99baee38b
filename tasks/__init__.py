"""ManiSkill tasks and agents of s2r (imported as ``s2r.tasks``): the Kinova Gen3 agent, GraspDice-v1, the expert."""

from .kinova_gen3 import KinovaGen3
from .grasp_dice import GraspDiceEnv
from .expert import DiceExpert

__all__ = ["KinovaGen3", "GraspDiceEnv", "DiceExpert"]
