"""The robot's side: load a bundle, read MCAP camera logs, adapt frames, run the policy. Torch, mcap and cv2 only:
nothing here imports ManiSkill or SAPIEN (import-linter checks it), and torch loads only when a policy does."""

from .bundle import BundleError, Policy, check_bundle_files, load_policy

__all__ = ["BundleError", "Command", "Onboard", "Policy", "check_bundle_files", "load_policy"]


def __getattr__(name: str):
    # the on-robot runner needs the decoders (cv2, mcap): loaded when asked for, so that a bundle check stays light
    if name in ("Command", "Onboard"):
        from . import onboard

        return getattr(onboard, name)
    raise AttributeError(f"module 's2r.deploy' has no attribute {name!r}")
