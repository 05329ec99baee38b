"""s2r transfer: the calibration's maths against hand values, and the whole pipeline end to end at small scale."""

import json
import shutil
import sys

import numpy as np
import pytest

from conftest import ROOT, run_cli
from s2r.gap.calibration import fit, leave_one_domain_out, predict, summarize
from s2r.transfer import verdict_lines


def pair(policy, domain, success, **gap):
    return dict(policy=policy, domain=domain, success_rate=success, episodes=100, gap=gap)


def test_calibration_fits_a_line_predicts_inside_its_range_and_refuses_outside():
    pairs = [pair("a", f"d{i}", 0.9 - 0.2 * g, frechet=g) for i, g in enumerate([0.0, 1.0, 2.0, 3.0])]
    cal = fit(pairs, "frechet")
    assert cal["slope"] == pytest.approx(-0.2) and cal["intercept"] == pytest.approx(0.9)
    assert cal["residual_std"] == pytest.approx(0.0, abs=1e-9) and cal["gap_range"] == [0.0, 3.0]
    p = predict(cal, 1.5)
    assert p["predicted_success"] == pytest.approx(0.6) and p["interval95"] == pytest.approx([0.6, 0.6])
    far = predict(cal, 10.0)
    assert far["predicted_success"] is None and "outside the calibrated range" in far["note"]
    assert fit(pairs[:2], "frechet") is None  # two points: no line with a residual


def test_beyond_a_bundles_own_range_the_pooled_calibration_predicts_where_it_reaches():
    from s2r.gap.calibration import _with_pooled

    own = fit([pair("a", f"d{i}", 0.9 - 0.2 * g, frechet=g) for i, g in enumerate([0.0, 1.0, 2.0, 3.0])], "frechet")
    # every bundle's domains reach to gap 8: a line 0.8 - 0.1 g with residuals +-0.05 there
    pooled = fit([pair("p", f"d{i}", 0.8 - 0.1 * g + r, frechet=g)
                  for i, (g, r) in enumerate(zip([0.0, 4.0, 6.0, 8.0], [0.05, -0.05, -0.05, 0.05]))], "frechet")
    cal = _with_pooled(own, pooled)
    assert predict(cal, 1.5)["predicted_success"] == pytest.approx(0.6)  # inside its own range: its own line
    beyond = predict(cal, 6.0)
    assert beyond["predicted_success"] == pytest.approx(0.8 - 0.6, abs=0.02) and beyond["borrowed"]
    assert "pooled calibration" in beyond["note"] and beyond["interval95"][1] - beyond["interval95"][0] > 0.1
    far = predict(cal, 20.0)  # beyond every bundle's domains too: still not extrapolated
    assert far["predicted_success"] is None and "outside the calibrated range" in far["note"]
    assert _with_pooled(None, pooled)["borrowed"] and _with_pooled(own, None) == own


def test_the_interval_is_the_lines_prediction_interval_wider_at_the_range_edge():
    # gaps 0..3, successes 0.9 - 0.2 g with residuals +-0.05: s = sqrt(4 * 0.05^2 / (4 - 2)) = 0.0707
    pairs = [pair("a", f"d{i}", 0.9 - 0.2 * g + r, frechet=g)
             for i, (g, r) in enumerate(zip([0.0, 1.0, 2.0, 3.0], [0.05, -0.05, -0.05, 0.05]))]
    cal = fit(pairs, "frechet")
    assert cal["residual_std"] == pytest.approx(np.sqrt(0.01 / 2)) and cal["gap_sxx"] == pytest.approx(5.0)
    centre, edge = predict(cal, 1.5), predict(cal, 3.0)
    # at the mean: sqrt(1 + 1/4); at the edge, 1.5 from it: sqrt(1 + 1/4 + 1.5^2 / 5)
    half = lambda p: (p["interval95"][1] - p["interval95"][0]) / 2  # noqa: E731
    assert half(centre) == pytest.approx(1.96 * np.sqrt(0.005) * np.sqrt(1.25))
    assert half(edge) == pytest.approx(1.96 * np.sqrt(0.005) * np.sqrt(1.25 + 2.25 / 5))


def test_mmrv_ranks_the_policies_of_each_domain_as_simplerenv_and_pooled_across_domains():
    pairs = [pair("a", "d0", 0.9, g=0.1), pair("b", "d0", 0.7, g=0.2),
             pair("a", "d1", 0.4, g=0.5), pair("b", "d1", 0.6, g=0.15)]
    s = summarize(pairs, metrics=("g",))["metrics"]["g"]
    # within each domain the smaller gap is the better policy: no violation (SimplerEnv's setting)
    assert s["mmrv"] == 0.0 and s["mmrv_per_domain"] == {"d0": 0.0, "d1": 0.0}
    # pooled, b in d1 (gap 0.15) is ranked above b in d0 (0.2) but succeeds 0.1 less: (0, .1, 0, .1) -> 0.05
    assert s["mmrv_pooled"] == pytest.approx(0.05)
    # a policy failing everywhere (0-2%) has no order of domains to rank: its rho is undefined, not noise
    flat = pairs + [pair("c", "d0", 0.02, g=0.9), pair("c", "d1", 0.0, g=0.8)]
    assert summarize(flat, metrics=("g",))["metrics"]["g"]["spearman_within"]["c"] is None


def test_a_policy_has_an_order_of_domains_only_beyond_binomial_noise():
    from s2r.gap.calibration import has_order

    rates = lambda *s: [pair("a", f"d{i}", x / 100) for i, x in enumerate(s)]  # noqa: E731  (100 episodes each)
    # 30 vs 70 of 100: expected 50 each, chi2 = 4 * 20^2 / 50 = 32 (p ~ 1e-8); 16 points over six domains at
    # ~55% (chi2 7.8 on 5 dof, p 0.17) is what one rate spreads to
    assert has_order(rates(30, 70)) and not has_order(rates(50, 50))
    assert not has_order(rates(49, 58, 55, 64, 65, 54)) and has_order(rates(49, 58, 55, 64, 65, 54, 30))
    assert not has_order(rates(0, 0, 0)) and not has_order(rates(100, 100))


def test_a_log_without_commanded_actions_is_predicted_from_the_label_free_fallback():
    from s2r.gap.calibration import predicted_success

    pairs = [pair("a", f"d{i}", 0.9 - 0.2 * i, open_loop_error=0.05 + 0.01 * i, frechet=1.0 + i * (1 + 0.3 * (i == 2)))
             for i in range(4)]
    res = summarize(pairs, metrics=("open_loop_error", "frechet"))
    cal = res["calibrations"]["a"]
    assert cal["metric"] == "open_loop_error" and cal["fallback"]["metric"] == "frechet"
    assert res["label_free"]["headline"]["metric"] == "frechet"
    with_actions = predicted_success(cal, dict(frechet=2.0, open_loop_error=dict(mean=0.065)))
    assert with_actions["predicted_success"] == pytest.approx(0.6) and with_actions["metric"] == "open_loop_error"
    without = predicted_success(cal, dict(frechet=2.0, open_loop_error=dict(note="no logged action topic")))
    assert without["metric"] == "frechet" and "needs the commanded actions" in without["note"]
    assert without["predicted_success"] == pytest.approx(cal["fallback"]["intercept"] + 2.0 * cal["fallback"]["slope"])
    # a pad-miss headline also needs the joint states: a log with the commands but none says so
    no_joints = predicted_success(dict(cal, metric="weighted_pad_miss_0.2"), dict(frechet=2.0, open_loop_error=dict(
        mean=0.065, late_miss_fraction=0.2, early_miss_fraction=0.5, pad_miss_fraction=None)))
    assert no_joints["metric"] == "frechet" and "the commanded actions and the joint states" in no_joints["note"]
    # so do the headlines built on the pad misses whose names do not say so: the close family, the phase mixes
    for metric in ("graded_0.4_close_1.0", "phase_mix_5"):
        note = predicted_success(dict(cal, metric=metric), dict(frechet=2.0, open_loop_error=dict(mean=0.065)))["note"]
        assert "the commanded actions and the joint states" in note


def test_the_fallback_refuses_a_log_that_another_label_free_metric_shows_unlike_every_domain():
    from s2r.gap.calibration import predicted_success

    pairs = [pair("a", f"d{i}", 0.9 - 0.2 * i, open_loop_error=0.05 + 0.01 * i, frechet=1.0 + i, ood=0.4 + 0.1 * i)
             for i in range(4)]
    cal = summarize(pairs, metrics=("open_loop_error", "frechet", "ood"))["calibrations"]["a"]
    assert cal["fallback"]["envelope"] == {"frechet": [1.0, 4.0], "ood": [0.4, pytest.approx(0.7)]}
    no_actions = dict(open_loop_error=dict(note="no logged action topic"))
    inside = predicted_success(cal, dict(no_actions, frechet=2.0, ood=dict(mean=0.5)))
    assert inside["predicted_success"] == pytest.approx(0.7, abs=1e-6)
    # the fallback's own metric may be in range: a log far from every calibrated domain by the other is refused
    fb = cal["fallback"]["metric"]
    odd = dict(no_actions, frechet=2.0 if fb == "frechet" else 40.0, ood=dict(mean=0.5 if fb == "ood" else 9.0))
    out = predicted_success(cal, odd)
    assert out["predicted_success"] is None and "looks unlike all of them" in out["note"]


def test_the_headline_rule_weighs_ranking_within_each_policy_beside_pooled_pearson():
    from s2r.gap.calibration import rank_score

    # telling working policies from a broken one (Pearson -0.95) while ordering each one's domains backwards ...
    level = dict(pearson=-0.95, spearman_within={"a": 1.0, "b": 1.0, "c": None}, mmrv=0.10)
    # ... ranks worse than a metric a little weaker pooled that orders every policy's domains right
    rank = dict(pearson=-0.85, spearman_within={"a": -1.0, "b": -1.0, "c": None}, mmrv=0.0)
    assert rank_score(rank) == pytest.approx(-0.925) and rank_score(level) == pytest.approx(0.125)
    assert rank_score(dict(pearson=None, spearman_within={}, mmrv=None)) == 2.0  # nothing known: last


def test_the_headline_is_the_metric_that_ranks_success_chosen_without_the_held_out_domain():
    rng = np.random.default_rng(0)
    pairs = []
    for pol, fragility in (("weak", 1.0), ("strong", 0.4)):
        for d, g in enumerate(np.linspace(0.0, 1.0, 6)):
            # a policy-sensitive gap (as the policy's own features make it): the weak policy's grows faster
            x = fragility * g
            pairs.append(pair(pol, f"d{d}", 0.95 - 0.9 * x, good=x, noise=float(rng.random())))
    res = summarize(pairs, metrics=("good", "noise"))
    assert res["headline"]["metric"] == "good" and set(res["headline"]["lodo_picks"].values()) == {"good"}
    assert res["headline"]["pearson"] < -0.5 and res["metrics"]["good"]["spearman_within"] == {"strong": -1.0,
                                                                                              "weak": -1.0}
    lodo = leave_one_domain_out(pairs, ("good", "noise"))
    assert len(lodo["predictions"]) == 12 and all(p["metric"] == "good" for p in lodo["predictions"])
    # inside each policy's other domains the line is exact; its extreme domains lie outside them, and there the
    # pooled line predicts where every policy's domains together reach (both d0s at gap 0: with d0 out strong's
    # own gaps start at 0.08, weak's at 0.2, all of them at 0.08, within the 10% margin; strong's d5 at 0.4, its
    # own ending at 0.32, weak's at 0.8) and refuses beyond every domain (weak's d5 at 1.0): not extrapolated
    inside = [p for p in lodo["predictions"] if p["domain"] not in ("d0", "d5")]
    assert all(p["within_10"] and "pooled" not in (p["note"] or "") for p in inside)
    edge = {(p["policy"], p["domain"]): p for p in lodo["predictions"] if p not in inside}
    refused = edge.pop(("weak", "d5"))
    assert refused["predicted"] is None and "outside the calibrated range" in refused["note"]
    assert all(p["within_10"] and "pooled calibration" in p["note"] for p in edge.values())
    assert res["headline"]["mmrv"] == 0.0 and res["headline"]["lodo_within_10"] == pytest.approx(11 / 12)
    assert res["headline"]["lodo_refused"] == 1 and res["headline"]["lodo_within_10_of_predicted"] == 1.0
    assert set(res["calibrations"]) == {"weak", "strong"}
    # beside the hits, what a perfect score would reach in the same loop at 100 episodes a pair: the two policies'
    # ceilings, weighted by their pairs (6 each)
    ceilings = [res["rank_ceilings"][p]["within_10"] for p in ("weak", "strong")]
    assert res["headline"]["lodo_within_10_ceiling"] == pytest.approx(np.mean(ceilings)) and min(ceilings) > 0.85
    # and what no gap at all reaches: each held-out rate as its policy's mean over its other five domains, which is
    # off by 1.2 x (the policy's mean - the rate). Strong's rates run 0.95 down to 0.59 by 0.072 (mean 0.77): only
    # its middle two are within 10 points (0.043 off); weak's run 0.95 to 0.05 by 0.18 (mean 0.5): its middle two
    # are 0.108 off. 2 of 12
    assert res["headline"]["lodo_within_10_no_gap"] == pytest.approx(2 / 12)
    # the held-out predictions keep each policy's order (weak's refused d5 left out)
    assert res["headline"]["lodo_rank_within"] == pytest.approx({"strong": 1.0, "weak": 1.0})


def test_a_prediction_says_whether_its_line_was_shown_to_rank_that_policys_looks():
    from s2r.gap.calibration import predicted_success

    # "ranks": success falls with the gap in every domain; "misorders": the same gaps, its successes shuffled
    # (rho +0.3 over its five domains, each rate far beyond binomial noise from the others)
    gaps = [0.1, 0.2, 0.3, 0.4, 0.5]
    pairs = [pair("ranks", f"d{i}", 0.9 - g, frechet=g) for i, g in enumerate(gaps)]
    pairs += [pair("misorders", f"d{i}", s, frechet=g) for i, (g, s) in enumerate(zip(gaps, [0.5, 0.8, 0.3, 0.9, 0.6]))]
    cals = summarize(pairs, metrics=("frechet",))["calibrations"]
    good, bad = cals["ranks"]["validation"], cals["misorders"]["validation"]
    assert good["spearman"] == pytest.approx(-1.0) and good["ranks"] and good["domains"] == 5
    assert bad["spearman"] == pytest.approx(0.3) and not bad["ranks"]
    assert good["lodo_pairs"] == bad["lodo_pairs"] == 5 and good["lodo_within_10"] >= 3
    assert cals["ranks"]["pooled"]["validation"]["policies"] == 2
    mine = predicted_success(cals["ranks"], dict(frechet=0.25))
    assert mine["predicted_success"] == pytest.approx(0.65) and mine["caution"] is None
    assert mine["validation"] == good
    theirs = predicted_success(cals["misorders"], dict(frechet=0.25))
    assert theirs["predicted_success"] is not None and theirs["validation"] == bad
    assert "not validated as ranking" in theirs["caution"] and "rho 0.30" in theirs["caution"]
    # beyond its own domains, the pooled line it borrows answers for itself: no per-policy caution
    far = predicted_success(dict(cals["misorders"], gap_range=[0.1, 0.2]), dict(frechet=0.45))
    assert far["borrowed"] and far["caution"] is None and "pearson" in far["validation"]
    assert bad["rank_ceiling"]["reaches"] > 0.9 and "more episodes" not in theirs["caution"]  # the score's fault
    # a policy whose five rates lie within 16 points at 100 episodes: little beyond binomial noise to rank, and
    # the caution says that more episodes, not another score, would tell
    close = [pair("close", f"d{i}", s, frechet=g) for i, (g, s) in enumerate(zip(gaps, [0.62, 0.5, 0.66, 0.54, 0.58]))]
    cal = summarize(pairs + close, metrics=("frechet",))["calibrations"]["close"]
    assert cal["validation"]["rank_ceiling"]["reaches"] < 0.5
    assert "more episodes per domain" in predicted_success(cal, dict(frechet=0.25))["caution"]


def test_a_held_out_policy_is_scored_by_the_headline_and_line_chosen_without_it():
    from s2r.gap.calibration import held_out_policies

    pairs = []
    for pol, level in (("a", 0.9), ("b", 0.85), ("new", 0.95)):
        for d, g in enumerate(np.linspace(0.0, 1.0, 6)):
            # "good" ranks every policy's domains; "noise" ranks a and b by chance alone and "new" perfectly
            noise = [0.3, 0.1, 0.5, 0.2, 0.4, 0.0][d] if pol != "new" else g
            pairs.append(pair(pol, f"d{d}", level - 0.8 * g + (0.15 if pol == "new" else 0.0) * g, good=g,
                              noise=noise))
    h = held_out_policies(pairs, ["new"], metrics=("good", "noise"))
    assert h["metric"] == "good" and h["chosen_on"] == ["a", "b"]
    r = h["policies"]["new"]
    assert r["spearman"] == pytest.approx(-1.0) and r["pairs"] == 6 and r["success_range"] == pytest.approx([0.3, 0.95])
    # the others' line (success 0.875 - 0.8 gap) is off for "new" by 0.075 + 0.15 gap: within 10 points at gap 0 alone
    assert r["pooled_within_10"] == 1 and r["pooled_refused"] == 0


@pytest.mark.heavy
def test_transfer_end_to_end_on_an_unseen_domain_file_resumes_and_calibrates_the_replay(bundle, tmp_path):
    """Shipped domains and one written here from docs/domains.md's format: logs recorded, replayed through the
    bundle, closed-loop success measured, transfer.json + PNG + a video per pair; a second run resumes from the
    pairs; the bundle's calibration makes `s2r replay` report a predicted success (or why not)."""
    pol = tmp_path / "policy"
    shutil.copytree(bundle, pol)
    (tmp_path / "mine.yaml").write_text("name: mine\nbase: full\nlighting: {ambient: [0.7, 0.8]}\n"
                                        "camera: {offset_xyz: [0.015, 0.02]}\n")  # moved beyond training's 10 mm
    out = tmp_path / "t"
    args = ["transfer", "--policies", str(pol), "--domains", "grey_dice", "overexposed", str(tmp_path / "mine.yaml"),
            "--out", str(out), "--episodes", "2", "--log-episodes", "1", "--num-envs", "1"]
    r = run_cli(*args, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads((out / "transfer.json").read_text())
    assert len(res["pairs"]) == 3 and {p["domain"] for p in res["pairs"]} == {"grey_dice", "overexposed", "mine"}
    assert all(p["episodes"] == 2 and p["gap"]["frechet"] is not None for p in res["pairs"])
    assert set(res["metrics"]) >= {"frechet", "kid", "ood", "action_gap", "open_loop_error"}
    assert "rank_bar_ceiling" in res["headline"]  # None or a share: how much of the rank bar the noise leaves
    assert any("meet the rank bar" in line for line in verdict_lines(res))
    assert (out / "transfer.png").stat().st_size > 1000
    assert len(list((out / "videos").glob("*/episode_*.mp4"))) == 3
    mtime = (out / "pairs" / "policy__mine.json").stat().st_mtime
    r = run_cli(*args, timeout=300)
    assert r.returncode == 0 and (out / "pairs" / "policy__mine.json").stat().st_mtime == mtime
    # a pair kept from before a gap metric existed: replayed again for it, its closed-loop episodes kept
    kept = out / "pairs" / "policy__grey_dice.json"
    old = json.loads(kept.read_text())
    del old["gap"]["late_miss_fraction"]
    kept.write_text(json.dumps(old))
    ev_mtime = (out / "eval" / "policy__grey_dice.json").stat().st_mtime
    r = run_cli(*args, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    again = json.loads(kept.read_text())
    assert "late_miss_fraction" in again["gap"] and again["success_rate"] == old["success_rate"]
    assert (out / "eval" / "policy__grey_dice.json").stat().st_mtime == ev_mtime
    # more episodes asked of finished pairs: only the seeds after theirs run, merged; the gap is kept
    before = json.loads((out / "eval" / "policy__mine.json").read_text())
    rep_mtime = (out / "replay" / "policy__mine" / "report.json").stat().st_mtime
    r = run_cli(*args[:-5], "3", *args[-4:], timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    after = json.loads((out / "eval" / "policy__mine.json").read_text())
    assert after["episodes"] == 3 and after["successes"][:2] == before["successes"] and len(after["lengths"]) == 3
    assert after["success_rate"] == pytest.approx(sum(after["successes"]) / 3)
    assert json.loads((out / "pairs" / "policy__mine.json").read_text())["episodes"] == 3
    assert (out / "replay" / "policy__mine" / "report.json").stat().st_mtime == rep_mtime
    assert sorted(p.name for p in (out / "eval").iterdir()) == [f"policy__{d}.json" for d in
                                                               ("grey_dice", "mine", "overexposed")]
    cal = json.loads((pol / "calibration.json").read_text())
    assert cal["metric"] == res["headline"]["metric"] and cal["pairs"] == 3
    assert cal["validation"]["domains"] == 3 and cal["validation"]["lodo_pairs"] == 3
    # the gap logs are at the policy's own size: the domain's sensor effects as the closed loop sees them
    assert all(p["log_size"] == 64 for p in res["pairs"]) and res["config"]["log_size"] == 64
    r = run_cli("replay", "--policy", str(pol), "--mcap", str(out / "logs" / "mine_64px.mcap"), "--out",
                str(tmp_path / "rep"), "--no-figures")
    assert r.returncode == 0, r.stderr[-2000:]
    topic = json.loads((tmp_path / "rep" / "report.json").read_text())["files"][0]["topics"][0]
    pred = topic["prediction"]
    assert pred["predicted_success"] is not None or "outside the calibrated range" in pred["note"]
    if pred["predicted_success"] is not None:  # the report says how the line that made it fared
        md = (tmp_path / "rep" / "report.md").read_text()
        assert pred["validation"] and ("calibration domains" in md or "the pooled line over" in md)
    # the headline that chooses each policy's approach share, fixed in advance: the same pairs, nothing rerun
    r = run_cli(*args, "--headline", "phase_mix_per_policy", timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    mixed = json.loads((out / "transfer.json").read_text())
    assert mixed["headline"]["metric"] == "phase_mix_per_policy"
    assert mixed["headline"]["mix_per_policy"] == {"policy": 2}
    assert all(p["gap"]["phase_mix_per_policy"] == p["gap"]["phase_mix_2"] for p in mixed["pairs"])  # no order: k 2
    # (a calibration on the mix needs its spread: this tiny bundle's misses are alike in all three looks)
    assert mixed["calibrations"]["policy"] is None or mixed["calibrations"]["policy"]["metric"] == "phase_mix_2"
    if mixed["calibrations"]["policy"] is None:  # the earlier table's calibration is kept, and the run says so
        assert "left as it was" in r.stdout and json.loads((pol / "calibration.json").read_text()) == cal
    assert (out / "replay" / "policy__mine" / "report.json").stat().st_mtime == rep_mtime
    # the blend of the mix and the virtual loop, fixed in advance: every gap log was re-driven by the policy
    r = run_cli(*args, "--headline", "phase_mix_virtual_blend", timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    blended = json.loads((out / "transfer.json").read_text())
    assert blended["headline"]["metric"] == "phase_mix_virtual_blend"
    assert all(p["gap"]["virtual_loop"] is not None for p in blended["pairs"])
    assert (out / "replay" / "policy__mine" / "report.json").stat().st_mtime == rep_mtime
    # the matched camera: each look's mount read from a depth log; `mine`'s (15-20 mm off) is outside `full`'s, so
    # its pair runs closed loop in `full` with the camera so mounted, and the composite verdict joins the headline's
    # (ten episodes, the default: one episode's reading is that episode's own mount, which `full` draws up to its
    # 10 mm edge, plus the reading's +2 mm; ten episodes' mean sits near the centre, docs/decisions.md 2026-12-24)
    r = run_cli(*args, "--matched-camera", timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads((out / "transfer.json").read_text())
    comp = res["composite"]
    assert comp["flagged"] == ["mine"] and comp["readings"]["overexposed"]["outside"] == [], comp["readings"]
    assert {"along the view", "across x", "across y"} <= set(comp["readings"]["mine"]["outside"])
    assert sorted(p.name for p in (out / "matched").iterdir()) == ["policy__mine.json"]
    q = next(q for q in comp["predictions"] if q["domain"] == "mine")
    assert q["metric"] == "matched_camera"
    assert q["predicted"] == json.loads((out / "matched" / "policy__mine.json").read_text())["success_rate"]
    assert any(line.startswith("  composite") for line in verdict_lines(res))
    assert (out / "replay" / "policy__mine" / "report.json").stat().st_mtime == rep_mtime
    # scripts/bench_topup.py tops a pair up in the domain the table ran: a domain file by its path (its name is no
    # profile), on the seeds after the pair's own
    sys.path.insert(0, str(ROOT / "scripts"))
    from bench_topup import topped_up

    mine = [p for p in json.loads((out / "transfer.json").read_text())["pairs"] if p["domain"] == "mine"]
    done, ran = topped_up(out, pol, mine, 1)
    assert ran == 1 and done["mine"]["episodes"] == 1 and done["mine"]["seed"] == mine[0]["seed"] + mine[0]["episodes"]


def test_transfer_refuses_bad_input_in_one_line(bundle, tmp_path):
    for args, match in ((["--policies", str(tmp_path / "none"), "--domains", "grey_dice"], "not a folder"),
                        (["--policies", str(bundle), "--domains", "nosuch_domain"], "nosuch_domain"),
                        (["--policies", str(bundle), "--domains", "grey_dice", "--headline", "nosuch"], "--headline"),
                        # the shipped bundle's calibration.json is refitted by scripts/recalibrate.py, not overwritten
                        (["--policies", str(ROOT / "s2r" / "pretrained" / "gen3_grasp_dice"), "--domains",
                          "grey_dice"], "--no-calibrate")):
        r = run_cli("transfer", *args, "--out", str(tmp_path / "o"))
        lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip() and "WARN" not in ln]
        assert r.returncode == 2 and len(lines) == 1 and match in lines[0], r.stderr
    from s2r.transfer import TransferConfig, _check

    _check(TransferConfig(policies=[ROOT / "s2r" / "pretrained" / "gen3_grasp_dice"], domains=["grey_dice"],
                          out=tmp_path / "o", calibrate=False))  # evaluated and replayed, its calibration left alone


def test_the_loop_chooses_the_weight_of_the_early_misses_with_the_metric():
    """Success falls with late + 0.5 * early misses; late or early alone, or every miss alike, rank it worse: the
    weighted misses are derived from the two fractions of each pair, and the loop picks w = 0.5 in every fold."""
    rng = np.random.default_rng(1)
    pairs = []
    for pol in ("a", "b"):
        for d in range(6):
            late, early = rng.uniform(0.1, 0.5), rng.uniform(0.2, 0.9)
            pairs.append(pair(pol, f"d{d}", 0.95 - 0.8 * (late + 0.5 * early), late_miss_fraction=late,
                              early_miss_fraction=early))
    metrics = ("late_miss_fraction", "early_miss_fraction", "weighted_miss_0.0", "weighted_miss_0.5",
               "weighted_miss_1.0")
    res = summarize(pairs, metrics=metrics)
    assert res["pairs"][0]["gap"]["weighted_miss_0.5"] == pytest.approx(
        pairs[0]["gap"]["late_miss_fraction"] + 0.5 * pairs[0]["gap"]["early_miss_fraction"])
    assert set(res["headline"]["lodo_picks"].values()) == {"weighted_miss_0.5"}
    assert res["headline"]["spearman_within"] == {"a": -1.0, "b": -1.0}


def test_a_headline_fixed_in_advance_is_calibrated_in_every_fold_instead_of_chosen():
    """A metric chosen on earlier tables, tested on this one: every fold fits it (the better "good" is not picked),
    its figures are its own scores, and the verdict says it was fixed; a name that is no metric is refused."""
    pairs = []
    for pol, level in (("a", 0.9), ("b", 0.7)):
        for d, g in enumerate(np.linspace(0.0, 1.0, 6)):
            wobble = [0.05, -0.05, 0.0, 0.05, -0.05, 0.0][d]  # "rough" orders the domains a little less well
            pairs.append(pair(pol, f"d{d}", level - 0.6 * g, good=g, rough=g + wobble))
    chosen = summarize([dict(p, gap=dict(p["gap"])) for p in pairs], metrics=("good", "rough"))
    fixed = summarize(pairs, metrics=("good", "rough"), headline="rough")
    assert chosen["headline"]["metric"] == "good" and not chosen["headline"]["fixed_in_advance"]
    assert fixed["headline"]["metric"] == "rough" and fixed["headline"]["fixed_in_advance"]
    assert set(fixed["headline"]["lodo_picks"].values()) == {"rough"}
    assert all(p["metric"] == "rough" for p in fixed["lodo_predictions"])
    assert fixed["headline"]["pearson"] == fixed["metrics"]["rough"]["pearson"]
    assert fixed["calibrations"]["a"]["metric"] == "rough"
    with pytest.raises(ValueError, match="'nosuch' is not a gap metric"):
        summarize(pairs, metrics=("good", "rough"), headline="nosuch")


def test_the_turned_decisions_beside_the_late_pad_misses_are_derived_per_weight():
    from s2r.gap.calibration import LATE_WEIGHTS, METRICS, add_derived

    v = add_derived(dict(tta_miss_fraction=0.1, late_pad_miss_fraction=0.3))
    assert all(f"tta_late_pad_{w}" in METRICS for w in LATE_WEIGHTS)
    assert v["tta_late_pad_2.5"] == pytest.approx(0.1 + 2.5 * 0.3) and v["tta_late_pad_1.0"] == pytest.approx(0.4)
    assert add_derived(dict(tta_miss_fraction=0.1))["tta_late_pad_2.5"] is None  # a log without joint states


def test_the_premature_closes_beside_the_graded_misses_are_derived_per_weight():
    from s2r.gap.calibration import CLOSE_WEIGHTS, METRICS, add_derived, gap_values

    assert all(f"graded_0.4_close_{w}" in METRICS for w in CLOSE_WEIGHTS)
    v = gap_values(dict(open_loop_error=dict(late_tta_graded_pad_miss=0.3, early_tta_graded_pad_miss=0.5,
                                             tta_premature_close_fraction=0.05)))
    assert v["graded_0.4_close_2.0"] == pytest.approx(0.3 + 0.4 * 0.5 + 2 * 0.05)
    no_closes = add_derived(dict(late_tta_graded_pad_miss=0.3, early_tta_graded_pad_miss=0.5))
    assert no_closes["graded_0.4_close_1.0"] is None  # a replay without TTA


def test_recalibrate_refits_a_bundle_from_a_committed_table_with_a_headline_fixed_in_advance(tmp_path):
    """scripts/recalibrate.py: a table's pairs, the verdict with --headline, the bundle's calibration.json; a bad
    headline or policy in one line, exit 2."""
    import subprocess

    success = [0.9, 0.8, 0.6, 0.5, 0.3, 0.2]
    late, early = [0.9, 0.1, 0.8, 0.2, 0.7, 0.3], [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]  # the approach orders success
    pairs = [dict(policy="a", domain=f"d{i}", success_rate=s, episodes=100,
                  gap=dict(late_tta_graded_pad_miss=lt, early_tta_graded_pad_miss=e, tta_premature_close_fraction=0.0))
             for i, (s, lt, e) in enumerate(zip(success, late, early))]
    table = tmp_path / "table.json"
    table.write_text(json.dumps(dict(pairs=pairs)))

    def recal(*args):
        return subprocess.run([sys.executable, str(ROOT / "scripts" / "recalibrate.py"), "--table", str(table),
                               "--bundle", str(tmp_path), *args], capture_output=True, text=True, timeout=120)

    r = recal("--policy", "a", "--headline", "phase_mix_per_policy")
    assert r.returncode == 0, r.stderr
    cal = json.loads((tmp_path / "calibration.json").read_text())
    assert cal["metric"] == "phase_mix_7" and cal["validation"]["spearman"] == pytest.approx(-1.0)
    for args, match in ((["--policy", "a", "--headline", "nosuch"], "--headline"), (["--policy", "b"], "'b'")):
        r = recal(*args)
        lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
        assert r.returncode == 2 and len(lines) == 1 and match in lines[0], r.stderr


def test_rank_lenses_reads_another_policys_successes_and_scores_by_hand(tmp_path):
    """scripts/rank_lenses.py on a table worked out here: b's successes order a's looks exactly (+1), b's score
    reversed against a's successes (-1), a's own score in a's order but for one swap; c has no order."""
    import subprocess

    a, b = [0.9, 0.7, 0.5, 0.3, 0.1], [0.8, 0.6, 0.5, 0.4, 0.2]
    own_a, own_b = [0.1, 0.3, 0.2, 0.4, 0.5], [0.2, 0.3, 0.4, 0.5, 0.6]  # a's: looks 1 and 2 swapped
    gap = lambda x: dict(late_tta_graded_pad_miss=x, early_tta_graded_pad_miss=x, tta_premature_close_fraction=0.0,
                         frechet=1.0 + x, kid=x, ood=x, tta_miss_fraction=x)
    pairs = [dict(policy=p, domain=f"d{i}", success_rate=s, episodes=100, gap=gap(g))
             for p, ss, gs in (("a", a, own_a), ("b", b, own_b), ("c", [0.0] * 5, own_b))
             for i, (s, g) in enumerate(zip(ss, gs))]
    (tmp_path / "t.json").write_text(json.dumps(dict(pairs=pairs)))
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "rank_lenses.py"), str(tmp_path / "t.json"),
                        "--json", str(tmp_path / "out.json")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    rows = json.loads((tmp_path / "out.json").read_text())["tables"]["t.json"]
    assert set(rows) == {"a", "b"}  # c failed everywhere: no order to rank
    assert rows["a"]["measured_b"] == pytest.approx(1.0) and rows["a"]["lens_b"] == pytest.approx(-1.0)
    assert rows["a"]["own"] == pytest.approx(-0.9)  # one adjacent swap of five: 1 - 6 * 2 / (5 * 24)


def test_rank_learned_holds_each_table_out_and_never_trains_a_bundle_on_its_own_looks(tmp_path):
    """scripts/rank_learned.py on two tables worked out here: the misses order every policy's looks exactly, so
    weights fitted on the other table rank them at +1; a bundle on both tables (q) is never trained on its own
    looks; frozen weights applied to a table fit nothing and rank the same; a policy with no order is left out."""
    import subprocess

    success = [0.9, 0.7, 0.5, 0.3, 0.1]
    gap = lambda s, j: dict(miss_fraction=1.0 - s + 0.01 * j)  # a policy-specific offset: z-scores drop it
    tables = {}
    for label, pols in (("A", ("p_s1", "q")), ("B", ("p_s2", "q"))):
        pairs = [dict(policy=p, domain=f"d{i}", success_rate=s, episodes=100, gap=gap(s, j))
                 for j, p in enumerate(pols) for i, s in enumerate(success)]
        pairs += [dict(policy="flat", domain=f"d{i}", success_rate=0.0, episodes=100, gap=gap(0.0, i))
                  for i in range(5)]
        tables[label] = tmp_path / f"{label}.json"
        tables[label].write_text(json.dumps(dict(pairs=pairs)))

    def run(*args):
        r = subprocess.run([sys.executable, str(ROOT / "scripts" / "rank_learned.py"), *args],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        return r

    ab = [f"{k}={v}" for k, v in tables.items()]
    run(*ab, "--json", str(tmp_path / "held.json"), "--freeze", str(tmp_path / "w.json"))
    held = json.loads((tmp_path / "held.json").read_text())["tables"]
    assert set(held["A"]) == {"p_s1", "q"}  # flat failed everywhere: no order
    assert held["A"]["p_s1"]["learned"] == pytest.approx(1.0) and held["A"]["p_s1"]["blocks"] == 2
    assert held["A"]["q"]["blocks"] == 1  # B's q is the same bundle: left out of A's q's training
    w = json.loads((tmp_path / "w.json").read_text())
    assert w["features"] == ["miss_fraction"] and w["weights"][0] < 0  # more misses, less success
    run(f"B={tables['B']}", "--apply", str(tmp_path / "w.json"), "--json", str(tmp_path / "applied.json"))
    assert json.loads((tmp_path / "applied.json").read_text())["tables"]["B"]["q"]["learned"] == pytest.approx(1.0)


def test_check_look_prior_lends_a_recipes_order_from_its_other_tables_worked_by_hand(tmp_path):
    """scripts/check_look_prior.py on three tables worked out here: every clone of recipe r succeeds in the same
    order, and the score puts look d2 first on each (the look's own cost): the headline ranks each clone at rho 0.7
    (1 - 6 * 6 / 120), the siblings' successes at +1, and the headline plus the siblings'
    residuals at +1; the shipped bundle and a clone with no order are left out; a missing table is one line, exit
    2."""
    import subprocess

    success = [0.9, 0.7, 0.5, 0.3, 0.1]
    misses = [0.3, 0.5, 0.1, 0.7, 0.9]  # d2 scored the easiest
    gap = lambda m: dict(late_tta_graded_pad_miss=m, early_tta_graded_pad_miss=m, tta_premature_close_fraction=0.0)
    paths = []
    for seed in (1, 2, 3):
        pols = {f"r_s{seed}": success, "gen3_grasp_dice": success, f"flat_s{seed}": [0.0] * 5}
        pairs = [dict(policy=p, domain=f"d{i}", success_rate=ss[i], episodes=100, gap=gap(misses[i]))
                 for p, ss in pols.items() for i in range(5)]
        head = dict(mix_per_policy={p: 2 for p in pols},
                    spearman_within={f"r_s{seed}": -0.9, "gen3_grasp_dice": -0.9, f"flat_s{seed}": None})
        paths.append(tmp_path / f"t{seed}.json")
        paths[-1].write_text(json.dumps(dict(pairs=pairs, headline=head)))
    script = str(ROOT / "scripts" / "check_look_prior.py")
    r = subprocess.run([sys.executable, script, "--tables", *map(str, paths), "--out", str(tmp_path / "out.json")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "out.json").read_text())
    assert [row["policy"] for row in res["rows"]] == ["r_s1", "r_s2", "r_s3"]  # shipped and flat left out
    for row in res["rows"]:
        assert row["siblings"] == 2 and row["score"] == pytest.approx(0.7)
        assert row["prior"] == pytest.approx(1.0) and row["score_plus_offset"] == pytest.approx(1.0)
    assert res["at_bar"] == dict(score=0, prior=3, score_plus_offset=3)
    assert res["single_sibling"]["pairs"] == 6 and res["single_sibling"]["prior_at_bar"] == 1.0
    r = subprocess.run([sys.executable, script, "--tables", str(tmp_path / "nosuch.json")], capture_output=True,
                       text=True, timeout=120)
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "nosuch.json" in lines[0], r.stderr
