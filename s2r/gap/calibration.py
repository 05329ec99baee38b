"""From a transfer table to a verdict: how well each gap metric ranks success, the headline metric chosen by
leave-one-domain-out, and the calibration that turns a log's gap into a predicted success.

A pair is {policy, domain, gap: {metric: value}, success_rate, episodes}. Every gap metric grows with the gap, so a
good one correlates negatively with success. The headline is chosen inside the leave-one-domain-out loop: for each
domain, the metric that ranks best (``rank_score``: Pearson r pooled, Spearman rho within each policy, MMRV) on the
*other* domains is picked and calibrated there, and predicts that domain's pairs; the headline is the metric picked
in most folds. So the figures quoted for it (Pearson, MMRV on all pairs; the leave-one-out hits) were never used to
pick it fold by fold. A headline may instead be fixed in advance: one metric, or PER_POLICY, a family whose member
(the approach phase's share of the misses) each fold picks per policy on that policy's other domains.

Calibration: success ~ a + b * gap, least squares, clipped to [0, 1]; the interval is the line's 95% prediction
interval, 1.96 residual standard deviations widened by the gap's distance from the calibrated gaps' mean (a point
near the range's edge is predicted from a line less sure there; the binomial noise of the measured rates is part of
the residuals). One per bundle (its own pairs: a policy's robustness is its own), and a pooled one over every
bundle, nested in each bundle's: it predicts (flagged ``borrowed``, with its wider interval) where a gap lies beyond
the bundle's own domains but inside every bundle's, and a bundle without its own table borrows it whole. Outside
the range of every calibrated domain, no number is extrapolated.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from .validation import lodo_hit_share, mmrv, pearson, rank_ceiling, spearman

ORDER_P = 0.05
"""a policy has an order of domains to rank only where its successes differ between domains by more than binomial
noise: a chi-square test of one success rate for all its domains rejects at this level. Otherwise its
within-policy Spearman rho is left undefined, not noise (6 domains at ~55% drawn from one rate span 13 points on
average at 100 episodes a pair, so a fixed spread threshold of 10 points let noise through)"""


RANKS_RHO = -0.8
"""a calibration is validated as ranking its policy's looks where its metric's Spearman rho over that policy's own
calibration domains is at most this (the bar issue #15 sets); above it, the transfer table showed the metric
misorders that policy's domains (docs/decisions.md, 2026-12-18: the cloned-only and ADR policies), so a replay says
to trust its interval, not which of two logs will do better"""


def has_order(pairs: list[dict]) -> bool:
    """Whether one policy's successes over these domains differ by more than binomial noise (ORDER_P)."""
    from scipy.stats import chi2_contingency

    wins = np.array([round(p["success_rate"] * p["episodes"]) for p in pairs], float)
    n = np.array([p["episodes"] for p in pairs], float)
    if len(pairs) < 2 or wins.sum() == 0 or wins.sum() == n.sum():
        return False  # every episode failed (or succeeded) everywhere: one rate, nothing to order
    return bool(chi2_contingency(np.stack([wins, n - wins]), correction=False)[1] < ORDER_P)


LOG_SCALE = ("frechet", "ood", "open_loop_error", "position_error", "slide_error")
"""metrics that also compete on a log10 scale (``log_<name>``): a policy that fails a domain outright errs by 10x
what a working one does (a tcp 18 cm off against 2), and success, bounded at 0, is nearer linear in the log"""

EARLY_WEIGHTS = tuple(round(0.1 * k, 1) for k in range(11))
"""``weighted_miss_<w>`` = late_miss_fraction + w * early_miss_fraction, one metric per weight: a late miss (the
slide, the close, the lift) is final, an early one (the approach) is looked at again from nearer and corrected in
part, by how much depends on the policy and the look; the leave-one-domain-out loop picks w with the metric, on
the other domains (0: late misses alone; 1: every miss alike; docs/decisions.md, 2026-12-18 late morning);
``weighted_pad_miss_<w>`` the same of the pad misses (the error on the gripper's axes: s2r.gap.metrics.pad_misses),
``weighted_pad_excess_<w>`` of the pad excess (how far beyond the pads' tolerance: s2r.gap.metrics.pad_error_ratio)"""

LATE_WEIGHTS = (1.0, 1.5, 2.0, 2.5, 3.0)
"""``tta_late_pad_<w>`` = tta_miss_fraction + w * late_pad_miss_fraction, one metric per weight: the decisions a
little pixel noise turns (label-free: coin tosses in the closed loop, which the robust misses count only where a
copy also misses) beside the final decisions that miss on the pads' axes. It predicts a look's level better than the
robust misses and orders the looks of a policy near the floor worse (docs/decisions.md, 2026-12-22)"""

CLOSE_WEIGHTS = (1.0, 2.0, 4.0)
"""``graded_0.4_close_<w>`` = weighted_tta_graded_pad_miss_0.4 + w * tta_premature_close_fraction: the headline that
Tables R and S chose, beside the gripper closes on air that no later look undoes. Tried on those two tables' dumps
only, so it joins the candidates to be tested on the next table's protocol (docs/decisions.md, 2026-12-22)"""

PHASE_MIX = tuple(range(8))
"""``phase_mix_<k>`` = ((7 - k) * late_tta_graded_pad_miss + k * early_tta_graded_pad_miss) / 5 + 2 *
tta_premature_close_fraction: the graded misses with the approach's share k/7 (k = 2 is ``graded_0.4_close_2.0``).
Which phase a look's errors cost depends on the policy: the light clones fail in the approach, the full ones at the
close, and one fixed share misorders the looks of one or the other (docs/decisions.md, 2026-12-22 early afternoon).
Not among METRICS: the PER_POLICY headline chooses k per policy"""

PHASE_MIX_COMMON = 2
"""the share of a policy with no order to choose one by (has_order), and the one ties go nearer to"""

PER_POLICY = "phase_mix_per_policy"
"""the headline that chooses each policy's approach share (PHASE_MIX) by its own rho over its other looks, fold by
fold (leave_one_domain_out_per_policy). Its value in a pair's gap is the policy's mix matched (an affine map) to the
common mix's mean and sd over that policy's own pairs: the order within a policy and its own line are the mix's,
and the figures across policies (Pearson pooled, MMRV) compare every policy on the common mix's scale"""

REAIMED = "reaimed_phase_mix_per_policy"
"""the PER_POLICY headline on the re-aimed components (REAIMED_KEYS: the frames moved as a whole by the offset that
best explains the policy's disagreement with the logged commands, s2r.gap.reaim): a camera off its calibration,
which the closed loop re-aims around, is not counted against the policy (docs/decisions.md, 2026-12-24)"""

BLEND = "phase_mix_virtual_blend"
"""the headline that averages, per policy, its PER_POLICY mix and the virtual loop (``virtual_loop``: the grasp
where the policy would have gone, s2r.gap.virtual_loop), each z-scored over the policy's calibration domains; the
average re-standardized and mapped onto the common mix's mean and sd there, as PER_POLICY's value is. The misses at
the expert's poses and the grasp off them err on different looks (docs/decisions.md, 2026-12-23 night). A policy's
calibration keeps the constants (``blend``), so a replay computes the value from a log's gap"""

REAIMED_PREFIX = "reaimed_"
REAIMED_KEYS = ("late_tta_graded_pad_miss", "early_tta_graded_pad_miss", "tta_premature_close_fraction")
"""the headline's components as the replay's camera re-aim computes them on the moved frames (``gap.reaim``:
s2r.gap.reaim), under these names with REAIMED_PREFIX; their phase mixes are ``reaimed_phase_mix_<k>``"""

METRICS = ("frechet", "kid", "ood", "ood_fraction", "action_gap", "open_loop_error", "position_error",
           "gripper_disagreement", "miss_fraction", "rel_miss_fraction", "late_miss_fraction", "slide_error",
           "slide_miss_fraction", "pad_miss_fraction", "late_pad_miss_fraction",
           *(f"log_{m}" for m in LOG_SCALE), *(f"weighted_miss_{w}" for w in EARLY_WEIGHTS),
           *(f"weighted_pad_miss_{w}" for w in EARLY_WEIGHTS), "pad_excess", "late_pad_excess",
           *(f"weighted_pad_excess_{w}" for w in EARLY_WEIGHTS),
           "tta_miss_fraction", "tta_shift", *(f"weighted_tta_pad_miss_{w}" for w in EARLY_WEIGHTS),
           *(f"weighted_tta_graded_pad_miss_{w}" for w in EARLY_WEIGHTS),
           *(f"tta_late_pad_{w}" for w in LATE_WEIGHTS), *(f"graded_0.4_close_{w}" for w in CLOSE_WEIGHTS),
           "virtual_loop")
"""the candidates; the last of them: the test-time augmentation's own share of moved decisions (label-free), and the
weighted pad misses counted robustly: a frame misses where the policy's action on it or on a perturbed copy misses
(s2r.gap.metrics.open_loop_agreement's ``views``): a camera off its calibration makes steady errors that the closed
loop's next look corrects, a dark room decisions that a little noise turns, and the plain pad misses rank the two
the wrong way round (docs/decisions.md, 2026-12-21); and the robust misses *graded* (half a miss beyond the pads'
tolerance, a whole one beyond twice it), which keep ordering the looks of a policy that misses nearly everywhere;
the turned decisions beside the plain late pad misses (LATE_WEIGHTS); the premature closes (CLOSE_WEIGHTS); and the
virtual loop's grasps (s2r.gap.virtual_loop)"""


def gap_values(gap: dict) -> dict:
    """A replay topic's ``gap`` section as {metric: value} (None where the report has none)."""
    ood, ole, tta = gap.get("ood") or {}, gap.get("open_loop_error") or {}, gap.get("tta") or {}
    v = dict(frechet=gap.get("frechet"), kid=gap.get("kid"), ood=ood.get("mean"),
             ood_fraction=ood.get("fraction_over_1"), action_gap=(gap.get("actions") or {}).get("mean_w1_over_sim_std"),
             open_loop_error=ole.get("mean"), position_error=ole.get("position_error_m"),
             gripper_disagreement=ole.get("gripper_disagreement"), miss_fraction=ole.get("miss_fraction"),
             rel_miss_fraction=ole.get("rel_miss_fraction"), late_miss_fraction=ole.get("late_miss_fraction"),
             early_miss_fraction=ole.get("early_miss_fraction"), pad_miss_fraction=ole.get("pad_miss_fraction"),
             late_pad_miss_fraction=ole.get("late_pad_miss_fraction"),
             early_pad_miss_fraction=ole.get("early_pad_miss_fraction"), pad_excess=ole.get("pad_excess"),
             late_pad_excess=ole.get("late_pad_excess"), early_pad_excess=ole.get("early_pad_excess"),
             slide_error=ole.get("slide_error_m"), slide_miss_fraction=ole.get("slide_miss_fraction"),
             late_tta_pad_miss_fraction=ole.get("late_tta_pad_miss_fraction"),
             early_tta_pad_miss_fraction=ole.get("early_tta_pad_miss_fraction"),
             late_tta_graded_pad_miss=ole.get("late_tta_graded_pad_miss"),
             early_tta_graded_pad_miss=ole.get("early_tta_graded_pad_miss"),
             premature_close_fraction=ole.get("premature_close_fraction"),
             tta_premature_close_fraction=ole.get("tta_premature_close_fraction"),
             tta_miss_fraction=tta.get("miss_fraction"), tta_shift=tta.get("shift_m"),
             virtual_loop=(gap.get("virtual_loop") or {}).get("score"))
    reaim = gap.get("reaim") or {}
    for m in REAIMED_KEYS:
        v[REAIMED_PREFIX + m] = reaim.get(m)
    return add_derived(v)


def add_derived(values: dict) -> dict:
    """``values`` with the metrics derived from others added where missing (pairs written before they existed):
    its LOG_SCALE metrics' log10, the weighted misses (EARLY_WEIGHTS), the robust ones among them, the turned
    decisions beside the late pad misses (LATE_WEIGHTS), the premature closes beside the graded ones
    (CLOSE_WEIGHTS) and the phase mixes (PHASE_MIX)."""
    for m in LOG_SCALE:
        x = values.get(m)
        values.setdefault(f"log_{m}", float(np.log10(x)) if x is not None and x > 0 else None)
    for name, late_key, early_key in (("weighted_miss", "late_miss_fraction", "early_miss_fraction"),
                                      ("weighted_pad_miss", "late_pad_miss_fraction", "early_pad_miss_fraction"),
                                      ("weighted_pad_excess", "late_pad_excess", "early_pad_excess"),
                                      ("weighted_tta_pad_miss", "late_tta_pad_miss_fraction",
                                       "early_tta_pad_miss_fraction"),
                                      ("weighted_tta_graded_pad_miss", "late_tta_graded_pad_miss",
                                       "early_tta_graded_pad_miss")):
        late, early = values.get(late_key), values.get(early_key)
        for w in EARLY_WEIGHTS:
            values.setdefault(f"{name}_{w}", None if late is None or early is None else float(late + w * early))
    tta, late = values.get("tta_miss_fraction"), values.get("late_pad_miss_fraction")
    for w in LATE_WEIGHTS:
        values.setdefault(f"tta_late_pad_{w}", None if tta is None or late is None else float(tta + w * late))
    graded, closes = values.get("weighted_tta_graded_pad_miss_0.4"), values.get("tta_premature_close_fraction")
    for w in CLOSE_WEIGHTS:
        values.setdefault(f"graded_0.4_close_{w}", None if graded is None or closes is None else
                          float(graded + w * closes))
    for pre in ("", REAIMED_PREFIX):
        late, early = values.get(f"{pre}late_tta_graded_pad_miss"), values.get(f"{pre}early_tta_graded_pad_miss")
        closes = values.get(f"{pre}tta_premature_close_fraction")
        for k in PHASE_MIX:
            values.setdefault(pre + mix_name(k), None if late is None or early is None or closes is None else
                              phase_mix(late, early, closes, k))
    return values


def phase_mix(late: float, early: float, closes: float, k: int) -> float:
    """The phase mix with the approach's share k/7 (PHASE_MIX): the one formula, here and in s2r.gap.reaim."""
    return float(((7 - k) * late + k * early) / 5 + 2 * closes)


def mix_name(k: int, pre: str = "") -> str:
    """The phase mix with share k; ``pre`` REAIMED_PREFIX: of the re-aimed components."""
    return f"{pre}phase_mix_{k}"


def mix_share(calibration: dict | None) -> int:
    """The approach share k of a calibration's phase mix (its metric ``phase_mix_<k>``, re-aimed or not), else the
    common one (PHASE_MIX_COMMON)."""
    metric = (calibration or {}).get("metric")
    return next((k for k in PHASE_MIX for pre in ("", REAIMED_PREFIX) if metric == mix_name(k, pre)),
                PHASE_MIX_COMMON)


def predicted_success(calibration: dict | None, gap: dict) -> dict:
    """What a replay reports for one topic: the bundle's calibration applied to its gap, or why there is none. A
    log without the commanded actions has no open-loop metric: then the calibration's label-free fallback, made
    only where every label-free metric lies in the range of the calibrated domains (``envelope``): one image
    statistic inside its range says little about a log that another shows unlike all of them."""
    if calibration is None:
        return dict(predicted_success=None, note="this bundle has no calibration.json: run `s2r transfer` with it")
    values = gap_values(gap)
    if calibration.get("blend") is not None:
        values[BLEND] = blend_value(values, calibration["blend"])
    fb = calibration.get("fallback")
    if values.get(calibration["metric"]) is None and fb is not None:
        needs = "the commanded actions" + (" and the joint states" if needs_joint_states(calibration["metric"]) else "")
        why = (f"no {calibration['metric']} for this log (it needs {needs}): predicted from "
               f"{fb['metric']}, the best metric without them")
        out = _outside_envelope(fb, values) or _validated(fb, predict(fb, values.get(fb["metric"])))
        return dict(out, note=why + (f"; {out['note']}" if out.get("note") else ""))
    return _validated(calibration, predict(calibration, values.get(calibration["metric"])))


def needs_joint_states(metric: str) -> bool:
    """Whether a metric counts misses on the gripper's axes, which the log's joint states give (the pad misses and
    everything built on them: the graded misses, the close family, the phase mixes)."""
    return ("pad_" in metric or metric.startswith(("graded_", "phase_mix_", REAIMED_PREFIX))
            or metric == "virtual_loop")


def _validated(cal: dict, out: dict) -> dict:
    """A prediction with the validation of the line that made it (the bundle's own, or the pooled one it borrowed)
    and, where that line was not shown to rank its policy's looks (RANKS_RHO), a caution saying what to trust."""
    if out.get("predicted_success") is None:
        return out
    line = cal["pooled"] if out.get("borrowed") and cal.get("pooled") else cal
    v = line.get("validation")
    if v is None:  # a calibration written before validations were kept
        return out
    caution = None
    if "spearman" in v and not v["ranks"]:
        rho = "no order beyond binomial noise" if v["spearman"] is None else f"Spearman rho {v['spearman']:.2f}"
        caution = (f"{line['metric']} is not validated as ranking this policy's looks: on its {v['domains']} "
                   f"calibration domains it gave {rho} (a ranking needs <= {RANKS_RHO}); the interval holds the "
                   f"level, not which of two logs will do better")
        ceiling = v.get("rank_ceiling")
        if ceiling is not None and ceiling["reaches"] < 0.5:
            caution += (f". Its domains' successes differ little beside their binomial noise: a perfect score would "
                        f"reach that bar in {ceiling['reaches']:.0%} of re-measurements, so more episodes per "
                        f"domain, not another score, is what would tell")
    return dict(out, validation=v, caution=caution)


def _outside_envelope(cal: dict, values: dict) -> dict | None:
    """A refusal where one of the calibration's envelope metrics lies outside its calibrated range (10% margin)."""
    for m, (lo, hi) in (cal.get("envelope") or {}).items():
        x = values.get(m)
        if x is not None and np.isfinite(x) and _outside(x, lo, hi):
            return dict(predicted_success=None, note=f"{m} {x:.4g} lies outside the calibrated domains' range "
                        f"[{lo:.4g}, {hi:.4g}]: the log looks unlike all of them, not extrapolated")
    return None


def envelope(pairs: list[dict], metrics) -> dict:
    """{metric: [min, max]} over these pairs, for the metrics they all have."""
    out = {}
    for m in metrics:
        x, _, _ = _xy(pairs, m)
        if len(x):
            out[m] = [float(x.min()), float(x.max())]
    return out


def _xy(pairs: list[dict], metric: str) -> tuple[np.ndarray, np.ndarray, list[dict]]:
    keep = [p for p in pairs if p["gap"].get(metric) is not None and np.isfinite(p["gap"][metric])]
    return (np.array([p["gap"][metric] for p in keep], float), np.array([p["success_rate"] for p in keep], float),
            keep)


def _num(x: float) -> float | None:
    return float(x) if x is not None and np.isfinite(x) else None


def metric_scores(pairs: list[dict], metric: str) -> dict:
    """Pearson r (pooled), Spearman rho within each policy (None where it has no order to rank: has_order), and MMRV
    (proxy = -gap) two ways: SimplerEnv's, over the policies of one domain (its evaluation setting) and averaged
    over the domains with two or more policies (``mmrv``, per domain in ``mmrv_per_domain``), and over every pair
    at once (``mmrv_pooled``: stricter, a pair of one domain against a pair of another counts too)."""
    x, y, keep = _xy(pairs, metric)
    within = {}
    for pol in sorted({p["policy"] for p in keep}):
        xs, ys, mine = _xy([p for p in keep if p["policy"] == pol], metric)
        within[pol] = _num(spearman(xs, ys)) if has_order(mine) else None
    per_domain = {}
    for dom in sorted({p["domain"] for p in keep}):
        xs, ys, _ = _xy([p for p in keep if p["domain"] == dom], metric)
        if len(xs) > 1:
            per_domain[dom] = _num(mmrv(-xs, ys))
    rhos = [v for v in within.values() if v is not None]
    doms = [v for v in per_domain.values() if v is not None]
    return dict(pearson=_num(pearson(x, y)), spearman_within=within, spearman_within_max=max(rhos) if rhos else None,
                mmrv=float(np.mean(doms)) if doms else None, mmrv_per_domain=per_domain,
                mmrv_pooled=_num(mmrv(-x, y)), pairs=len(keep))


def fit(pairs: list[dict], metric: str) -> dict | None:
    """success ~ a + b * gap on these pairs; None with fewer than 3 usable pairs or no spread in the gap."""
    x, y, _ = _xy(pairs, metric)
    if len(x) < 3 or x.std() == 0:
        return None
    b, a = np.polyfit(x, y, 1)
    resid = y - np.clip(a + b * x, 0, 1)
    return dict(metric=metric, intercept=float(a), slope=float(b), residual_std=float(resid.std(ddof=2)),
                gap_range=[float(x.min()), float(x.max())], pairs=int(len(x)), gap_mean=float(x.mean()),
                gap_sxx=float(((x - x.mean()) ** 2).sum()))


def predict(cal: dict, gap: float | None) -> dict:
    """A calibration's predicted success at ``gap``, with a 95% interval; says so outside the calibrated range."""
    if gap is None or not np.isfinite(gap):
        return dict(predicted_success=None, note=f"no {cal['metric']} for this log")
    lo, hi = cal["gap_range"]
    if _outside(gap, lo, hi):
        wider = cal.get("pooled")
        if wider is not None and not _outside(gap, *wider["gap_range"]):
            return dict(predict(wider, gap), borrowed=True, note=f"{cal['metric']} {gap:.4g} lies outside this "
                        f"bundle's calibrated range [{lo:.4g}, {hi:.4g}]: predicted from the pooled calibration over "
                        f"every bundle ({wider['pairs']} pairs), with its wider interval")
        return dict(predicted_success=None, note=f"{cal['metric']} {gap:.4g} lies outside the calibrated range "
                    f"[{lo:.4g}, {hi:.4g}]: not extrapolated")
    s = float(np.clip(cal["intercept"] + cal["slope"] * gap, 0, 1))
    half = 1.96 * cal["residual_std"] * _leverage(cal, gap)
    return dict(predicted_success=s, interval95=[max(0.0, s - half), min(1.0, s + half)], metric=cal["metric"],
                gap=float(gap), note=None)


def _outside(x: float, lo: float, hi: float) -> bool:
    """Outside [lo, hi] widened by 10% of its span on each side: the calibrated range, for any metric."""
    span = hi - lo
    return x < lo - 0.1 * span or x > hi + 0.1 * span


def _leverage(cal: dict, gap: float) -> float:
    """The prediction interval's widening at ``gap``: sqrt(1 + 1/n + (gap - mean)^2 / Sxx) (1 for a calibration
    written before it kept the mean and Sxx)."""
    if "gap_sxx" not in cal or not cal["gap_sxx"]:
        return 1.0
    return float(np.sqrt(1 + 1 / cal["pairs"] + (gap - cal["gap_mean"]) ** 2 / cal["gap_sxx"]))


def rank_score(scores: dict) -> float:
    """How well a metric ranks, from its metric_scores: the mean of its pooled Pearson r and its mean Spearman rho
    within the policies that have an order to rank (both -1 at best), plus its MMRV. Pearson alone rewards a
    metric that only tells working policies from broken ones; rho within alone ignores the policies' levels."""
    rhos = [v for v in scores["spearman_within"].values() if v is not None]
    r = scores["pearson"] if scores["pearson"] is not None else 1.0
    return (r + (float(np.mean(rhos)) if rhos else 1.0)) / 2 + (scores["mmrv"] if scores["mmrv"] is not None else 1.0)


def choose(pairs: list[dict], metrics=METRICS) -> str:
    """The metric that ranks success best on these pairs (the smallest rank_score)."""
    return min(metrics, key=lambda m: rank_score(metric_scores(pairs, m)))


def leave_one_domain_out(pairs: list[dict], metrics=METRICS) -> dict:
    """Each domain held out in turn: choose and calibrate on the others (pooled over policies, then per policy
    where it has >= 3 other pairs), predict the held-out pairs. Returns the picks and each pair's prediction."""
    picks, preds = {}, []
    for dom in sorted({p["domain"] for p in pairs}):
        train = [p for p in pairs if p["domain"] != dom]
        m = picks[dom] = choose(train, metrics)
        pooled = fit(train, m)
        preds += [_held_out(p, train, m, pooled) for p in pairs if p["domain"] == dom]
    return dict(picks=picks, predictions=preds)


def _held_out(p: dict, train: list[dict], metric: str, pooled: dict | None) -> dict:
    """One held-out pair predicted by its policy's line on ``train`` (the pooled line nested), on ``metric``."""
    cal = _with_pooled(fit([q for q in train if q["policy"] == p["policy"]], metric), pooled)
    pr = predict(cal, p["gap"].get(metric)) if cal else dict(predicted_success=None, note="too few pairs")
    hit = pr["predicted_success"] is not None and abs(pr["predicted_success"] - p["success_rate"]) <= 0.10
    return dict(policy=p["policy"], domain=p["domain"], metric=metric, measured=p["success_rate"],
                predicted=pr["predicted_success"], within_10=bool(hit), note=pr.get("note"))


def choose_mix(pairs: list[dict], pre: str = "") -> int:
    """One policy's approach share (PHASE_MIX): the k whose mix has the lowest Spearman rho over these pairs of it,
    ties to the nearer PHASE_MIX_COMMON; that one where its successes have no order (has_order)."""
    if not has_order(pairs):
        return PHASE_MIX_COMMON

    def rho(k: int) -> float:
        x, y, _ = _xy(pairs, mix_name(k, pre))
        r = spearman(x, y) if len(x) > 2 else np.nan
        return round(float(r), 9) if np.isfinite(r) else 1.0  # rounded: a tie in float noise is a tie

    return min(PHASE_MIX, key=lambda k: (rho(k), abs(k - PHASE_MIX_COMMON)))


def leave_one_domain_out_per_policy(pairs: list[dict], blend: bool = False, pre: str = "") -> dict:
    """The PER_POLICY loop: each domain held out in turn, each policy's share chosen on its own other pairs
    (choose_mix) and its line (with the pooled line on that mix nested) fitted there. ``blend``: the BLEND loop,
    each policy's constants (blend_norm) also taken from its other pairs, and the lines fitted on the blend. Returns
    the picks ({domain: {policy: k}}), each pair's prediction, and each policy's share (``mixes``: the one picked in
    most of its folds, ties to the nearer PHASE_MIX_COMMON). ``pre``: the mixes of the re-aimed components (REAIMED)."""
    picks, preds = {}, []
    policies = sorted({p["policy"] for p in pairs})
    for dom in sorted({p["domain"] for p in pairs}):
        train, held = [p for p in pairs if p["domain"] != dom], [p for p in pairs if p["domain"] == dom]
        ks = {pol: choose_mix([q for q in train if q["policy"] == pol], pre) for pol in policies}
        picks[dom] = {p["policy"]: ks[p["policy"]] for p in held}
        if blend:
            norms = {pol: blend_norm([q for q in train if q["policy"] == pol], ks[pol]) for pol in policies}
            fold = _blended(train, norms)
            line = fit(fold, BLEND)
            preds += [_held_out(p, fold, BLEND, line) for p in _blended(held, norms)]
            continue
        pooled = {k: fit(train, mix_name(k, pre)) for k in {ks[p["policy"]] for p in held}}  # once per share picked
        preds += [_held_out(p, train, mix_name(ks[p["policy"]], pre), pooled[ks[p["policy"]]]) for p in held]
    mixes = {}
    for pol in policies:
        counts = Counter(f[pol] for f in picks.values() if pol in f)
        mixes[pol] = min(counts, key=lambda k: (-counts[k], abs(k - PHASE_MIX_COMMON)))
    return dict(picks=picks, predictions=preds, mixes=mixes)


def blend_norm(pairs: list[dict], k: int) -> dict | None:
    """One policy's BLEND constants from its pairs (its calibration domains): the mean and sd of its mix (share k),
    of the virtual loop, of the two z-scores' average and of the common mix; None with fewer than 3 pairs that have
    them all, or no spread in the mix, the loop or their average."""
    names = (mix_name(k), "virtual_loop", mix_name(PHASE_MIX_COMMON))
    have = [p for p in pairs if all(p["gap"].get(m) is not None and np.isfinite(p["gap"][m]) for m in names)]
    if len(have) < 3:
        return None
    m, v, c = (np.array([p["gap"][n] for p in have], float) for n in names)
    if m.std() == 0 or v.std() == 0:
        return None
    z = ((m - m.mean()) / m.std() + (v - v.mean()) / v.std()) / 2
    if z.std() == 0:
        return None
    return dict(k=k, mix=[float(m.mean()), float(m.std())], virtual_loop=[float(v.mean()), float(v.std())],
                z_sd=float(z.std()), common=[float(c.mean()), float(c.std())])


def blend_value(values: dict, norm: dict | None) -> float | None:
    """A gap's BLEND value under one policy's constants (blend_norm); None where it lacks the mix or the loop."""
    if norm is None:
        return None
    m, v = values.get(mix_name(norm["k"])), values.get("virtual_loop")
    if m is None or v is None:
        return None
    z = ((m - norm["mix"][0]) / norm["mix"][1] + (v - norm["virtual_loop"][0]) / norm["virtual_loop"][1]) / 2
    return float(norm["common"][0] + norm["common"][1] * z / norm["z_sd"])


def _blended(pairs: list[dict], norms: dict) -> list[dict]:
    """Copies of ``pairs`` with their BLEND value under their policy's constants."""
    return [dict(p, gap={**p["gap"], BLEND: blend_value(p["gap"], norms.get(p["policy"]))}) for p in pairs]


def add_matched(pairs: list[dict], mixes: dict, pre: str = "") -> None:
    """Each pair's PER_POLICY value (REAIMED's with ``pre``), in place: its policy's mix (``mixes``) mapped affinely
    onto the common mix's mean and sd over that policy's pairs (the common mix itself where the policy's mix has no
    spread)."""
    common, name = mix_name(PHASE_MIX_COMMON, pre), REAIMED if pre else PER_POLICY
    for pol, k in mixes.items():
        mine = [p for p in pairs if p["policy"] == pol and p["gap"].get(mix_name(k, pre)) is not None
                and p["gap"].get(common) is not None]
        a = np.array([p["gap"][mix_name(k, pre)] for p in mine], float)
        c = np.array([p["gap"][common] for p in mine], float)
        matched = (a - a.mean()) / a.std() * c.std() + c.mean() if len(a) and a.std() > 0 else c
        for p, v in zip(mine, matched):
            p["gap"][name] = float(v)


def _with_pooled(own: dict | None, pooled: dict | None) -> dict | None:
    """A bundle's calibration with the pooled one nested (``pooled``: it predicts where the bundle's own domains do
    not reach but every bundle's do), or the pooled one itself, marked borrowed, where the bundle has too few pairs."""
    if own is None:
        return None if pooled is None else dict(pooled, borrowed=True,
                                                note="pooled over every policy: too few pairs of its own")
    return own if pooled is None else dict(own, pooled=pooled)


def policy_ceiling(pairs: list[dict]) -> dict:
    """One policy's rank_ceiling over its pairs: how well a perfect score could rank them (RANKS_RHO's bar) given
    the binomial noise of their success rates."""
    return rank_ceiling([p["success_rate"] for p in pairs], [p["episodes"] for p in pairs], bar=-RANKS_RHO)


def rank_ceilings(pairs: list[dict]) -> dict:
    """{policy: policy_ceiling} over these pairs. It depends on the successes alone, not on any metric, so a verdict
    computes it once for all its metrics and calibrations."""
    return {pol: policy_ceiling([p for p in pairs if p["policy"] == pol])
            for pol in sorted({p["policy"] for p in pairs})}


def rank_bar_ceiling(pairs: list[dict], ceilings: dict) -> float | None:
    """How often a perfect score would meet the rank bar (RANKS_RHO) within every policy with an order (has_order) at
    once, at these episode counts: the product of their ceilings' ``reaches`` (each policy's episodes are its own,
    so their re-measurements are independent). Under 1 by more than a little, a table can miss the bar by the
    binomial noise alone; None where no policy has an order."""
    ordered = [pol for pol in ceilings if has_order([p for p in pairs if p["policy"] == pol])]
    return float(np.prod([ceilings[pol]["reaches"] for pol in ordered])) if ordered else None


def _with_validation(cal: dict | None, scores: dict, predictions: list[dict], policy: str | None,
                     ceiling: dict | None = None) -> dict | None:
    """A calibration with how its metric fared on the pairs it was fitted on (``validation``): for one policy's,
    the metric's Spearman rho over that policy's domains (None where it has no order: has_order), whether that
    ranks (RANKS_RHO), how well a perfect score could have ranked them (``ceiling``: its policy_ceiling), and how
    many of its pairs the leave-one-domain-out loop predicted within 10 points; for the pooled one (policy None), the
    pooled Pearson r and the loop's hit rate over every pair."""
    if cal is None:
        return None
    mine = [p for p in predictions if policy is None or p["policy"] == policy]
    v = dict(lodo_within_10=int(sum(p["within_10"] for p in mine)), lodo_pairs=len(mine))
    if policy is None:
        v.update(pearson=scores["pearson"], policies=len(scores["spearman_within"]))
    else:
        rho = scores["spearman_within"].get(policy)
        v.update(domains=cal["pairs"], spearman=rho, ranks=rho is not None and rho <= RANKS_RHO,
                 rank_ceiling=ceiling)
    return dict(cal, validation=v)


LABEL_FREE = ("frechet", "kid", "ood", "ood_fraction", "action_gap", "log_frechet", "log_ood", "tta_miss_fraction",
              "tta_shift")
"""metrics a log without the commanded actions still has (the open-loop ones compare the policy with them)"""


def check_headline(headline: str | None, metrics=METRICS) -> None:
    """A headline fixed in advance must be one of the candidates: a ValueError that names them otherwise."""
    if headline is not None and headline not in (PER_POLICY, BLEND, REAIMED) and headline not in metrics:
        import difflib

        near = difflib.get_close_matches(headline, metrics, n=3)
        raise ValueError(f"headline {headline!r} is not a gap metric; give one of the {len(metrics)} in "
                         f"s2r.gap.calibration.METRICS, {PER_POLICY}, {REAIMED} or {BLEND}"
                         + (f" (nearest: {', '.join(near)})" if near else ""))


def no_gap_baseline(pairs: list[dict]) -> float | None:
    """The leave-one-domain-out loop with no gap at all: each held-out rate predicted as its policy's mean over its
    other domains (a score with no spread: lodo_hit_share), weighted by pairs. The share within 10 points it reaches
    is what knowing each policy's level alone buys; on looks that barely move a policy it is high, and a score's
    hits count as evidence only beyond it. Counted on the measured rates, as the headline's lodo_within_10 is."""
    shares = []
    for pol in sorted({p["policy"] for p in pairs}):
        s = [p["success_rate"] for p in pairs if p["policy"] == pol]
        if len(s) >= 2:
            shares.append((lodo_hit_share(np.zeros(len(s)), [s]), len(s)))
    return float(np.average([h for h, _ in shares], weights=[k for _, k in shares])) if shares else None


def held_out_ranks(pairs: list[dict], predictions: list[dict]) -> dict:
    """Each policy's Spearman rho between its held-out predictions (the leave-one-domain-out loop's) and its
    measured successes, +1 at best; None where it has no order to rank (has_order) or fewer than 3 predictions
    were made. A harsher rank test than the headline's own order (spearman_within, which no calibration changes):
    each prediction comes from its own fold's line, and folds may pick different metrics."""
    out = {}
    for pol in sorted({p["policy"] for p in pairs}):
        made = [q for q in predictions if q["policy"] == pol and q["predicted"] is not None]
        ok = has_order([p for p in pairs if p["policy"] == pol]) and len(made) >= 3
        out[pol] = _num(spearman([q["predicted"] for q in made], [q["measured"] for q in made])) if ok else None
    return out


def _verdict(pairs: list[dict], metrics, ceilings: dict | None = None,
             fixed: str | None = None) -> tuple[dict, dict, dict]:
    """(the headline's figures, its metric under ``metric``; the leave-one-domain-out picks and predictions;
    dict(per_policy=its calibrations, pooled=the pooled one, scores=every metric's scores)). ``ceilings``: the
    pairs' rank_ceilings, where the caller has them already. ``fixed``: a headline fixed in advance (on earlier
    tables): every fold calibrates it instead of choosing, so the figures test that choice."""
    check_headline(fixed, metrics)
    ceilings = rank_ceilings(pairs) if ceilings is None else ceilings
    scores = {m: metric_scores(pairs, m) for m in metrics}
    policies = sorted({p["policy"] for p in pairs})
    if fixed in (PER_POLICY, BLEND, REAIMED):
        pre = REAIMED_PREFIX if fixed == REAIMED else ""
        lodo, metric_of = _per_policy_headline(pairs, scores, blend=fixed == BLEND, pre=pre)
        headline, common = fixed, mix_name(PHASE_MIX_COMMON, pre)
    else:
        lodo = (leave_one_domain_out(pairs, metrics if fixed is None else (fixed,))
                if len({p["domain"] for p in pairs}) > 1 else dict(picks={}, predictions=[]))
        counts = Counter(lodo["picks"].values())
        # the metric picked in most folds; a tie between folds' picks goes to the better rank on the whole table
        top = [m for m, c in counts.items() if c == max(counts.values())] if counts else list(metrics)
        headline = common = min(top, key=lambda m: rank_score(scores[m]))
        metric_of = {pol: headline for pol in policies}
    hits = [p["within_10"] for p in lodo["predictions"]]
    pooled_on = {m: _with_validation(fit(pairs, m), scores[m], lodo["predictions"], None)
                 for m in {common, *metric_of.values()}}
    pooled = pooled_on[common]
    cals = {pol: _with_pooled(_with_validation(fit([p for p in pairs if p["policy"] == pol], metric_of[pol]),
                                               scores[metric_of[pol]], lodo["predictions"], pol, ceilings[pol]),
                              pooled_on[metric_of[pol]])
            for pol in policies}
    for pol, norm in lodo.get("norms", {}).items():  # what a replay needs to compute the blend from a log's gap
        if cals.get(pol) is not None:
            cals[pol]["blend"] = norm
    made = [p["within_10"] for p in lodo["predictions"] if p["predicted"] is not None]
    # a refusal (the held-out gap outside the range the other domains calibrated) counts as a miss in
    # lodo_within_10; how many there were, and how the predictions that were made fared, beside it
    # what a perfect score would reach in the same loop at these episode counts (policy_ceiling's within_10, pair
    # by pair): below it by more than noise, the score's errors, not the binomial noise, are what misses
    sized = [(c["within_10"], sum(p["policy"] == pol for p in pairs)) for pol, c in ceilings.items()
             if c.get("within_10") is not None]
    figures = dict(metric=headline, **scores[headline], lodo_picks=lodo["picks"],
                   lodo_within_10=float(np.mean(hits)) if hits else None,
                   lodo_within_10_ceiling=float(np.average([w for w, _ in sized], weights=[k for _, k in sized]))
                   if sized else None,
                   lodo_within_10_no_gap=no_gap_baseline(pairs),
                   lodo_refused=int(len(hits) - len(made)),
                   lodo_within_10_of_predicted=float(np.mean(made)) if made else None,
                   lodo_rank_within=held_out_ranks(pairs, lodo["predictions"]),
                   rank_bar_ceiling=rank_bar_ceiling(pairs, ceilings),
                   fixed_in_advance=fixed is not None, **({"mix_per_policy": lodo["mixes"]} if "mixes" in lodo else {}))
    return figures, lodo, dict(per_policy=cals, pooled=pooled, scores=scores)


def _per_policy_headline(pairs: list[dict], scores: dict, blend: bool = False, pre: str = "") -> tuple[dict, dict]:
    """The PER_POLICY loop on these pairs ({"mixes": each policy's share} with its picks and predictions), each
    pair's PER_POLICY value added (add_matched), and {policy: its mix's metric}; ``scores`` gains PER_POLICY's and
    every mix's. ``blend``: the BLEND loop, each pair's BLEND value added under its policy's constants over all its
    pairs (``norms`` in the loop's dict), and {policy: BLEND}. ``pre``: the REAIMED loop, on the re-aimed mixes."""
    policies = sorted({p["policy"] for p in pairs})
    lodo = (leave_one_domain_out_per_policy(pairs, blend, pre) if len({p["domain"] for p in pairs}) > 1 else
            dict(picks={}, predictions=[], mixes={pol: PHASE_MIX_COMMON for pol in policies}))
    add_matched(pairs, lodo["mixes"], pre)
    scores.update({m: metric_scores(pairs, m) for m in (*(mix_name(k, pre) for k in PHASE_MIX),
                                                         REAIMED if pre else PER_POLICY)})
    if not blend:
        return lodo, {pol: mix_name(k, pre) for pol, k in lodo["mixes"].items()}
    lodo["norms"] = {pol: blend_norm([p for p in pairs if p["policy"] == pol], k) for pol, k in lodo["mixes"].items()}
    for p in pairs:
        p["gap"][BLEND] = blend_value(p["gap"], lodo["norms"][p["policy"]])
    scores[BLEND] = metric_scores(pairs, BLEND)
    return lodo, {pol: BLEND for pol in policies}


def summarize(pairs: list[dict], metrics=METRICS, headline: str | None = None) -> dict:
    """transfer.json's verdict: scores per metric, the headline (picked in most leave-one-domain-out folds) with
    its figures, the calibrations per policy and pooled, and each policy's rank ceiling (policy_ceiling: how
    well its measured successes could be ranked at all). The same for the metrics a log without commanded
    actions has (``label_free``): each calibration carries that one as its ``fallback``. Each pair's gap gains its
    derived metrics (log scale, weighted misses) in place. ``headline``: a metric fixed in advance (_verdict); the
    label-free fallback is still chosen fold by fold."""
    for p in pairs:
        add_derived(p["gap"])
    ceilings = rank_ceilings(pairs)
    figures, lodo, cal = _verdict(pairs, metrics, ceilings, headline)
    cals, label_free = cal["per_policy"], None
    free = [m for m in metrics if m in LABEL_FREE]
    if free and figures["metric"] not in free:
        fb_figures, fb_lodo, fb_cal = _verdict(pairs, free, ceilings)
        cals = {pol: dict(c, fallback=_with_envelope(fb_cal["per_policy"].get(pol), pairs, pol, free))
                if c is not None else None for pol, c in cals.items()}
        label_free = dict(headline=fb_figures, lodo_predictions=fb_lodo["predictions"])
    return dict(pairs=pairs, metrics=cal["scores"], headline=figures, lodo_predictions=lodo["predictions"],
                calibrations=cals, pooled_calibration=cal["pooled"], label_free=label_free, rank_ceilings=ceilings)


def held_out_policies(pairs: list[dict], held, metrics=METRICS, headline: str | None = None) -> dict:
    """What a new policy can expect of the verdict: the headline chosen and the pooled line fitted without the
    ``held`` policies, as for a table they were never in, then scored on each of them: the Spearman rho of its
    domains (None where it has no order: has_order) and how many of its pairs the pooled line (what a bundle without
    its own table borrows) predicts within 10 points. ``headline``: a metric fixed in advance (_verdict)."""
    import copy

    pairs = copy.deepcopy(pairs)  # the derived metrics are added in place
    for p in pairs:
        add_derived(p["gap"])
    rest = [p for p in pairs if p["policy"] not in held]
    figures, _, cal = _verdict(rest, metrics, fixed=headline)  # the headline and its pooled line alone
    # the pooled line's metric: the headline's, or with PER_POLICY the common mix, which a new policy borrows
    pooled = cal["pooled"]
    metric = pooled["metric"] if pooled else figures["metric"]
    out = {}
    for pol in held:
        x, y, keep = _xy([p for p in pairs if p["policy"] == pol], metric)
        preds = [predict(pooled, g)["predicted_success"] for g in x]
        hits = [s is not None and abs(s - t) <= 0.10 for s, t in zip(preds, y)]
        out[pol] = dict(pairs=len(keep), spearman=_num(spearman(x, y)) if has_order(keep) else None,
                        rank_ceiling=policy_ceiling(keep),
                        pooled_within_10=int(sum(hits)), pooled_refused=sum(s is None for s in preds),
                        success_range=[float(y.min()), float(y.max())] if len(y) else None)
    return dict(metric=metric, chosen_on=sorted({p["policy"] for p in rest}), policies=out)


def _with_envelope(cal: dict | None, pairs: list[dict], policy: str, metrics) -> dict | None:
    """A fallback calibration with the label-free metrics' range over the pairs it was fitted on (its policy's own,
    or every pair where it borrowed the pooled line)."""
    if cal is None:
        return None
    mine = [p for p in pairs if p["policy"] == policy]
    # no nested pooled line: the envelope of the bundle's own domains holds the fallback's metric too, so a gap
    # beyond them is refused before the pooled line could be reached
    cal = {k: v for k, v in cal.items() if k != "pooled"}
    return dict(cal, envelope=envelope(pairs if cal.get("borrowed") else mine, metrics))


__all__ = ["BLEND", "EARLY_WEIGHTS", "LABEL_FREE", "LATE_WEIGHTS", "LOG_SCALE", "METRICS", "ORDER_P", "RANKS_RHO",
           "PER_POLICY", "PHASE_MIX", "PHASE_MIX_COMMON", "REAIMED", "REAIMED_KEYS", "REAIMED_PREFIX", "phase_mix",
           "add_derived", "add_matched", "blend_norm", "blend_value",
           "check_headline", "choose",
           "choose_mix", "envelope", "fit", "gap_values", "has_order", "held_out_ranks", "leave_one_domain_out",
           "leave_one_domain_out_per_policy", "metric_scores", "mix_name", "mix_share", "needs_joint_states",
           "no_gap_baseline",
           "policy_ceiling", "predict", "predicted_success", "rank_bar_ceiling", "rank_ceilings", "rank_score",
           "summarize"]
