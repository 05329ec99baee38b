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


def moved_policy(act, du: int, dv: int):
    """``act`` on observations whose camera channels are moved right by du and down by dv (edge pixels
    repeated), as s2r.gap.reaim.shifted moves a log's frames."""
    import torch

    def pol(o):
        o = dict(o)
        for key in ("rgb", "depth"):
            if key in o:
                h, w = o[key].shape[1:3]
                ys = torch.clamp(torch.arange(h) - dv, 0, h - 1)
                xs = torch.clamp(torch.arange(w) - du, 0, w - 1)
                o[key] = o[key][:, ys][:, :, xs]
        return act(o)
    return pol


def run_bundle(bundle_dir: Path, out: Path, episodes: int) -> None:
    import torch

    from s2r.config import SEEDS, EnvConfig
    from s2r.deploy import load_policy
    from s2r.envs.vector import make_vector_env
    from s2r.evaluate import bundle_policy, evaluate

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
                           mean_error=float(np.mean(np.subtract(e, m))) if looks else None)
    err = np.array([r["emulated"] - r["measured"] for r in rows])
    return dict(pairs=len(rows), within_10=float(np.mean(np.abs(err) <= 0.10 + 1e-9)),
                mean_error=float(err.mean()), mean_abs_error=float(np.abs(err).mean()), per_policy=per, rows=rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bundles", nargs="+", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--summary", type=Path, help="print (and merge into this JSON's 'outcome') the comparison")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    if a.summary is None:
        for b in a.bundles:
            run_bundle(b, a.out, a.episodes)
        return
    s = summary(a.bundles, a.out)
    print(json.dumps({k: v for k, v in s.items() if k != "rows"}, indent=1))
    doc = json.loads(a.summary.read_text()) if a.summary.exists() else {}
    doc["outcome"] = s
    tmp = a.summary.with_suffix(".tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n")
    tmp.replace(a.summary)


if __name__ == "__main__":
    main()
