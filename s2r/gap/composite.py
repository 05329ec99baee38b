"""The composite verdict: the offline headline for every look, the matched camera for a look whose depth reads its
camera off the training mount ranges.

Every offline score tried on the transfer tables misjudges a wrist camera off its calibration (the closed loop
tolerates such a mount by its direction; docs/decisions.md, checks AA-AC), while a simulator with the camera mounted
as the depth log reads it predicts that look's success to about 5 points (checks AF, AG). The composite puts the two
together: a flagged look's pairs are predicted by the matched camera's success m, and their value on the headline's
scale is the gap at which the policy's own line, fitted on its unflagged pairs, gives m. Everything else is the
headline's, so the composite's Pearson r, Spearman rho and MMRV are comparable to it figure for figure.
"""

from __future__ import annotations

import numpy as np

from s2r.gap.calibration import PER_POLICY, fit, has_order, metric_scores

COMPOSITE = "composite_matched_camera"


def composite(pairs: list[dict], predictions: list[dict], matched: dict, metric: str = PER_POLICY) -> dict:
    """The composite of a table whose headline values (``metric``, in each pair's gap) and leave-one-domain-out
    ``predictions`` exist, with ``matched`` {(policy, domain): the matched camera's success} for the flagged pairs.
    Returns its metric_scores, its within-10 share over every pair, the pairs' composite values and predictions."""
    values, preds = [], []
    for pol in sorted({p["policy"] for p in pairs}):
        mine = [p for p in pairs if p["policy"] == pol]
        # a policy whose successes have no order keeps its headline values: the inverse of its flat line throws a
        # flagged look far out (Table AH's none clone: 1.49 to 2.01), which moves the pooled r and ranks nothing
        line = fit([p for p in mine if (pol, p["domain"]) not in matched], metric) if has_order(mine) else None
        for p in mine:
            m = matched.get((pol, p["domain"]))
            v = p["gap"].get(metric) if m is None or line is None else _inverse(line, m)
            values.append(dict(p, gap={**p["gap"], COMPOSITE: v}))
    for q in predictions:
        m = matched.get((q["policy"], q["domain"]))
        preds.append(q if m is None else dict(q, metric="matched_camera", predicted=float(m),
                                              within_10=bool(abs(m - q["measured"]) <= 0.10), note="matched camera"))
    hits = [q["within_10"] for q in preds]
    return dict(metric_scores(values, COMPOSITE), lodo_within_10=float(np.mean(hits)) if hits else None,
                flagged=sorted({d for _, d in matched}), values=[dict(policy=p["policy"], domain=p["domain"],
                success_rate=p["success_rate"], value=p["gap"][COMPOSITE]) for p in values], predictions=preds)


def _inverse(line: dict, success: float) -> float | None:
    """The gap at which ``line`` (fit: success ~ a + b gap) gives ``success``; None without a slope."""
    if not line["slope"]:
        return None
    return float((success - line["intercept"]) / line["slope"])


__all__ = ["COMPOSITE", "composite"]
