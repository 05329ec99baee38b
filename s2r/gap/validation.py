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


__all__ = ["mmrv", "pearson", "ranks", "spearman"]
