"""Domain-gap metrics (numpy only): Fréchet distance and KID in the policy's feature space, OOD scores, colour and
action-distribution gaps."""

from .metrics import ColorStats, OODScorer, action_gap, color_gap, feature_gap, frechet, kid, wasserstein_1d

__all__ = ["ColorStats", "OODScorer", "action_gap", "color_gap", "feature_gap", "frechet", "kid", "wasserstein_1d"]
