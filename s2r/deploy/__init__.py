"""The robot's side: load a bundle, read MCAP camera logs, adapt frames, run the policy. Torch, mcap and cv2 only:
nothing here imports ManiSkill or SAPIEN (import-linter checks it), and torch loads only when a policy does."""

from .bundle import BundleError, Policy, check_bundle_files, load_policy

__all__ = ["BundleError", "Policy", "check_bundle_files", "load_policy"]
