"""Domain-gap metrics (numpy only): Fréchet distance and KID in the policy's feature space, OOD scores, colour and
action-distribution gaps; and how well a score ranks success (Pearson, Spearman, SimplerEnv's MMRV)."""

from .metrics import ColorStats, OODScorer, action_gap, color_gap, feature_gap, frechet, kid, wasserstein_1d
from .validation import mmrv, pearson, spearman

__all__ = ["ColorStats", "OODScorer", "action_gap", "color_gap", "feature_gap", "frechet", "kid", "mmrv", "pearson",
           "spearman", "wasserstein_1d"]
