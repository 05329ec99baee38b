"""How well a score ranks and predicts closed-loop success: Pearson r, Spearman rho and SimplerEnv's MMRV.

MMRV (mean maximum rank violation; Li et al. 2024, "Evaluating Real-World Robot Manipulation Policies in
Simulation", SimplerEnv's ``mean_maximum_rank_violation``): for policies i, j with a proxy value p (higher =
predicted better) and a measured success s, i suffers a rank violation |s_i - s_j| when ``(p_i > p_j) != (s_i >
s_j)``; MMRV is the mean over i of the largest violation i suffers. 0: the proxy never misorders a pair; a
misordered pair costs what their successes differ by; a proxy tie between policies whose successes differ counts
(the strict comparison, as SimplerEnv's). SimplerEnv computes it over the policies of one evaluation setting; for a
gap score, where lower means closer to training, pass the negated score as the proxy.
"""

from __future__ import annotations

import numpy as np


def pearson(x, y) -> float:
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    if len(x) < 2 or x.std() == 0 or y.std() == 0:
        return float("nan")
    return float(np.corrcoef(x, y)[0, 1])


def ranks(x) -> np.ndarray:
    """1-based ranks, ties sharing their mean rank (what Spearman's rho takes)."""
    x = np.asarray(x, np.float64)
    order = np.argsort(x, kind="mergesort")
    r = np.empty(len(x))
    r[order] = np.arange(1, len(x) + 1)
    for v in np.unique(x):
        tie = x == v
        r[tie] = r[tie].mean()
    return r


def spearman(x, y) -> float:
    return pearson(ranks(x), ranks(y))


def mmrv(proxy, success) -> float:
    p, s = np.asarray(proxy, np.float64), np.asarray(success, np.float64)
    n = len(p)
    if n < 2:
        return float("nan")
    worst = np.zeros(n)
    for i in range(n):
        for j in range(n):
            if i != j and (p[i] > p[j]) != (s[i] > s[j]):
                worst[i] = max(worst[i], abs(s[i] - s[j]))
    return float(worst.mean())


def rank_ceiling(success, episodes, bar: float = 0.8, draws: int = 1000) -> dict:
    """How well any score could rank these measured success rates (one policy's, over its domains), given that each
    is a binomial estimate from ``episodes`` episodes. ``reliability``: the share of the rates' variance across
    domains that is not binomial noise (1 - mean p(1-p)/(n-1) / var p; classical test theory). The true rates are
    estimated as the measured ones shrunk toward their mean so that their variance is the reliable part; a perfect
    score (the true rates themselves) is then ranked against ``draws`` binomial re-measurements: ``median_rho``,
    the Spearman rho it reaches in the median draw, and ``reaches``, the share of draws where its rho is at least
    ``bar``. A ceiling under the bar says that more episodes per domain, not another score, is what that policy's
    ranking needs. ``within_10``: the same for the leave-one-domain-out predictions (lodo_hit_share): the share of
    held-out rates the perfect score's line, fitted on the other re-measured domains, predicts within 10 points.
    Seeded: the same table gives the same ceiling."""
    s, n = np.asarray(success, np.float64), np.asarray(episodes, np.float64)
    var = s.var(ddof=1) if len(s) > 1 else 0.0
    noise = float(np.mean(s * (1 - s) / np.maximum(n - 1, 1)))
    flat = len(s) < 3 or var <= 0  # too few domains, or one rate everywhere: no order; the measured rates stand
    rel = 0.0 if flat else max(0.0, 1.0 - noise / var)
    true = s if flat else np.clip(s.mean() + rel ** 0.5 * (s - s.mean()), 0, 1)
    again = np.random.default_rng(0).binomial(n.astype(int), true, size=(draws, len(s))) / n
    out = dict(reliability=float(rel), noise_sd=noise ** 0.5, success_sd=float(var) ** 0.5,
               within_10=lodo_hit_share(true, again) if len(s) >= 2 else None)
    if flat:
        return dict(out, median_rho=None, reaches=0.0)
    rhos = np.array([spearman(true, a) for a in again])
    rhos = np.where(np.isfinite(rhos), rhos, 0.0)  # a draw with every rate equal ranks nothing
    return dict(out, median_rho=float(np.median(rhos)), reaches=float(np.mean(rhos >= bar)))


def lodo_hit_share(score, measured, tolerance: float = 0.10) -> float:
    """The share of held-out predictions within ``tolerance`` when each domain's rate is predicted from a line
    fitted on the other domains (success ~ a + b * score, least squares, clipped to [0, 1]: the verdict's line per
    bundle, without its refusal beyond the calibrated range, so an upper bound of its loop), ``measured`` [draws,
    domains] re-measured rates, ``score`` [domains] one value per domain. Given the true rates as the score, it is
    how close any score can come at these episode counts: both the held-out rate and the rates the line is fitted on
    carry their binomial noise. A score with no spread over the other domains predicts their mean."""
    x, y = np.asarray(score, np.float64), np.atleast_2d(np.asarray(measured, np.float64))
    hits = []
    for i in range(len(x)):
        xo, yo = np.delete(x, i), np.delete(y, i, axis=1)
        sxx = ((xo - xo.mean()) ** 2).sum()
        slope = ((xo - xo.mean()) * (yo - yo.mean(1, keepdims=True))).sum(1) / sxx if sxx > 0 else 0.0
        pred = np.clip(yo.mean(1) + slope * (x[i] - xo.mean()), 0, 1)
        hits.append(np.abs(pred - y[:, i]) <= tolerance + 1e-9)
    return float(np.mean(hits))


__all__ = ["lodo_hit_share", "mmrv", "pearson", "rank_ceiling", "ranks", "spearman"]
