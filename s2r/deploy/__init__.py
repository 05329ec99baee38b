"""The robot's side: load a bundle, read MCAP camera logs, adapt frames, run the policy. Torch, mcap and cv2 only:
nothing here imports ManiSkill or SAPIEN (tests check it)."""

from .bundle import BundleError, Policy, load_policy

__all__ = ["BundleError", "Policy", "load_policy"]
