"""Check AC: does a camera off its calibration act on the closed loop as the whole-frame shift the re-aim finds?

For each bundle and each camera look of ``results/reaim_2026-12-24.json``, the bundle runs closed loop in its
training look (``full``, a camera on its calibration) with every frame it sees moved as a whole by minus the
re-aim's offset for that (bundle, look): the re-aim moves the miscalibrated frames by ``shift`` to make them look
calibrated to the policy, so the miscalibrated frames are the calibrated ones moved by ``-shift``. The success of
that emulation is set beside the camera look's measured success (the transfer tables' pairs). One cell (bundle,
look) at a time, each written atomically and skipped when it exists: a killed run resumes.

    python scripts/check_camera_emulation.py --bundles B1 B2 ... --out DIR [--episodes 100]
    python scripts/check_camera_emulation.py --bundles ... --out DIR --summary results/check_ac_2026-12-24.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

REAIM = Path(__file__).resolve().parents[1] / "results" / "reaim_2026-12-24.json"
TABLES = ("transfer_2026-12-23_y22", "transfer_2026-12-23_z23", "transfer_2026-12-24_aa24_camera_run1",
          "transfer_2026-12-24_aa24_s11", "transfer_2026-12-24_ab24")
CAMERA_LOOKS = ("nudged_camera", "shifted_camera", "mirrored_camera", "offset_camera", "tilted_camera",
                "twisted_camera", "backed_camera", "bumped_camera")


def cells(bundle: str) -> dict:
    """look -> the (du, dv) the policy's frames are moved by: minus the re-aim's offset; (0, 0) for the look
    itself."""
    shifts = json.loads(REAIM.read_text())["values"][bundle]
    out = {"training_look": (0, 0)}
    out.update({c: (-shifts[c]["shift"][0], -shifts[c]["shift"][1]) for c in CAMERA_LOOKS if c in shifts})
    return out


def run_bundle(bundle_dir: Path, out: Path, episodes: int) -> None:
    import torch

    from s2r.config import SEEDS, EnvConfig
    from s2r.deploy import load_policy
    from s2r.envs.vector import make_vector_env
    from s2r.evaluate import bundle_policy, evaluate, moved_policy

    todo = {k: v for k, v in cells(bundle_dir.name).items() if not (out / f"{bundle_dir.name}__{k}.json").exists()}
    if not todo:
        return
    torch.set_num_threads(2)
    bundle = load_policy(bundle_dir, with_reference=False)
    act = bundle_policy(bundle)
    env = EnvConfig(**bundle.meta["env"])
    env.profile = "full"
    envs = make_vector_env(env, 2)
    try:
        for look, (du, dv) in todo.items():
            t = time.time()
            res = evaluate(moved_policy(act, du, dv), envs, episodes, SEEDS.test.start,
                           desc=f"{bundle_dir.name} {look} ({du}, {dv})")
            rec = dict(bundle=str(bundle_dir), look=look, moved_by=[du, dv], episodes=episodes,
                       seed=SEEDS.test.start, success_rate=res["success_rate"], successes=res["successes"],
                       minutes=(time.time() - t) / 60)
            path = out / f"{bundle_dir.name}__{look}.json"
            tmp = path.with_suffix(".tmp")
            tmp.write_text(json.dumps(rec))
            tmp.replace(path)
            print(f"{bundle_dir.name} {look} moved by ({du}, {dv}): {res['success_rate']:.2f}", flush=True)
    finally:
        envs.close()


def measured() -> dict:
    root = REAIM.parent
    return {(p["policy"], p["domain"]): p["success_rate"]
            for t in TABLES for p in json.loads((root / f"{t}.json").read_text())["pairs"]}


def lodo_predictions(table: str, policy: str, looks) -> dict:
    """look -> the headline's leave-one-domain-out prediction for ``policy``: Table Y's committed ones, or the
    per-policy loop (s2r.gap.calibration) on a clone's table's pairs of ``looks`` alone."""
    from s2r.gap.calibration import add_derived, leave_one_domain_out_per_policy

    doc = json.loads((REAIM.parent / f"{table}.json").read_text())
    if "lodo_predictions" in doc:
        return {p["domain"]: p["predicted"] for p in doc["lodo_predictions"] if p["policy"] == policy}
    pairs = [p for p in doc["pairs"] if p["policy"] == policy and p["domain"] in looks]
    for p in pairs:
        add_derived(p["gap"])
    out = {}
    for q in leave_one_domain_out_per_policy(pairs)["predictions"]:
        out[q["domain"]] = q["predicted"] if q["predicted"] is not None else extrapolated(pairs, q)
    return out


def extrapolated(pairs: list[dict], q: dict) -> float:
    """A refused held-out prediction (its score outside the other looks' range), for ranking only: its fold's line
    at its score, clipped to [0, 1] (the amendment in results/check_ac_2026-12-24.json)."""
    from s2r.gap.calibration import fit

    cal = fit([p for p in pairs if p["domain"] != q["domain"]], q["metric"])
    x = next(p for p in pairs if p["domain"] == q["domain"])["gap"][q["metric"]]
    return float(np.clip(cal["intercept"] + cal["slope"] * x, 0, 1))


COMPOSITE = {"full_bc8_s9": "transfer_2026-12-23_y22", "full_bc20_s9": "transfer_2026-12-23_y22",
             "gen3_grasp_dice": "transfer_2026-12-23_y22", "light_bc1200_s9": "transfer_2026-12-23_y22",
             "full_bc8_s10": "transfer_2026-12-23_z23", "full_bc8_s11": "transfer_2026-12-24_aa24_s11"}
"""policy -> the table whose 18 Y looks the composite (predictions 4 and 5) ranks"""


def composite(policy: str, emu: dict, meas: dict) -> dict | None:
    """Predictions 4 and 5: over Table Y's 18 looks, those whose re-aim reads as a camera off its calibration
    predicted by their emulated success, the rest by the headline's leave-one-domain-out prediction."""
    from scipy.stats import spearmanr

    from s2r.gap.reaim import camera_off

    y = json.loads((REAIM.parent / "transfer_2026-12-23_y22.json").read_text())
    looks = sorted({p["domain"] for p in y["pairs"]})
    if policy not in COMPOSITE:
        return None
    shifts = json.loads(REAIM.read_text())["values"][policy]
    cam = [c for c in looks if c in shifts and camera_off(dict(shift_px=shifts[c]["shift"]), 64)]
    if any(c not in emu for c in cam):
        return None
    lodo = lodo_predictions(COMPOSITE[policy], policy, looks)
    pred = {c: emu[c] if c in cam else lodo[c] for c in looks}
    got = [meas[(policy, c)] for c in looks]
    return dict(camera_looks=cam, spearman=float(spearmanr([pred[c] for c in looks], got)[0]),
                spearman_lodo_alone=float(spearmanr([lodo[c] for c in looks], got)[0]),
                predicted={c: round(float(pred[c]), 4) for c in looks})


def summary(bundles: list[Path], out: Path) -> dict:
    from scipy.stats import spearmanr

    meas, rows, per = measured(), [], {}
    for b in bundles:
        emu = {json.loads(p.read_text())["look"]: json.loads(p.read_text())["success_rate"]
               for p in out.glob(f"{b.name}__*.json")}
        looks = [c for c in CAMERA_LOOKS if c in emu and (b.name, c) in meas]
        for c in looks:
            rows.append(dict(policy=b.name, look=c, emulated=emu[c], measured=meas[(b.name, c)],
                             moved_by=list(cells(b.name)[c])))
        e, m = [emu[c] for c in looks], [meas[(b.name, c)] for c in looks]
        per[b.name] = dict(looks=len(looks), training_look=emu.get("training_look"),
                           spearman=float(spearmanr(e, m)[0]) if len(looks) > 2 else None,
                           mean_error=float(np.mean(np.subtract(e, m))) if looks else None,
                           composite=composite(b.name, emu, meas))
    err = np.array([r["emulated"] - r["measured"] for r in rows])
    return dict(pairs=len(rows), within_10=float(np.mean(np.abs(err) <= 0.10 + 1e-9)),
                mean_error=float(err.mean()), mean_abs_error=float(np.abs(err).mean()), per_policy=per, rows=rows)


def check_parser(doc: str) -> argparse.ArgumentParser:
    """The flags every camera check takes: its bundles, its cells' folder, episodes a cell, the summary's JSON."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--bundles", nargs="+", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--summary", type=Path, help="print (and merge into this JSON's 'outcome') the comparison")
    return ap


def main() -> None:
    a = check_parser(__doc__).parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    if a.summary is None:
        for b in a.bundles:
            run_bundle(b, a.out, a.episodes)
        return
    write_outcome(a.summary, summary(a.bundles, a.out))


def write_outcome(path: Path, outcome: dict) -> None:
    """Print a check's outcome (its rows left out) and merge it into ``path``'s 'outcome', atomically."""
    print(json.dumps({k: v for k, v in outcome.items() if k != "rows"}, indent=1))
    doc = json.loads(path.read_text()) if path.exists() else {}
    doc["outcome"] = outcome
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n")
    tmp.replace(path)


if __name__ == "__main__":
    main()
