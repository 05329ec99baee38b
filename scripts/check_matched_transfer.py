"""Check AH's composite: a transfer table with its flagged camera looks predicted by the matched camera.

A look is flagged when its depth logs' mean mount reading (scripts/check_mount.py's results) lies outside the
`full` profile's camera ranges. For each flagged look and each of the table's bundles, the bundle runs closed loop
under `full` with the camera mounted at the reading (`s2r eval --profile full --camera-mount TX TY ALONG
--camera-across DX DY`, the tables' seeds), one cell at a time, a cell that exists skipped (a killed run resumes).
Then s2r.gap.composite scores the table with those cells in place of the headline on the flagged looks.

    python scripts/check_matched_transfer.py --table-out /work/cache/ah --readings results/mount_ah_2026-12-24.json \
        --cells /work/cache/ah_matched [--episodes 100] [--results results/check_ah_2026-12-24.json]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from s2r.config import SEEDS  # noqa: E402
from s2r.io import write_json  # noqa: E402


def flagged(readings: Path) -> dict:
    """look -> (its mean reading, the numbers outside `full`'s camera ranges), for the looks that have any."""
    from s2r.config import EnvConfig
    from s2r.deploy.mount import outside_training, training_bounds
    from s2r.export import camera_mount_json

    bounds = training_bounds(camera_mount_json(EnvConfig(profile="full")))
    out = {}
    for row in json.loads(readings.read_text())["domains"]:
        off = outside_training(row["mean"], bounds)
        if off:
            out[Path(row["domain"]).stem] = (row["mean"], off)
    return out


def matched_cell(bundle: str, look: str, mount: list, cells: Path, episodes: int) -> float:
    """The bundle's success under `full` with the camera at ``mount`` (run once, then read)."""
    path = cells / f"{Path(bundle).name}__{look}__matched.json"
    if not path.exists():
        cmd = [sys.executable, "-m", "s2r", "eval", "--policy", bundle, "--episodes", str(episodes),
               "--seed", str(SEEDS.test.start), "--num-envs", "2", "--profile", "full", "--out", str(path),
               "--camera-mount", *(f"{v:.4f}" for v in mount[:3]), "--camera-across", *(f"{v:.4f}" for v in mount[3:5])]
        print(" ".join(cmd[2:]), flush=True)
        subprocess.run(cmd, check=True)
    return json.loads(path.read_text())["success_rate"]


def main() -> None:
    from s2r.gap.calibration import PER_POLICY, summarize
    from s2r.gap.composite import composite

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--table-out", type=Path, required=True, help="the s2r transfer --out of the table")
    ap.add_argument("--readings", type=Path, required=True, help="scripts/check_mount.py --results of its looks")
    ap.add_argument("--cells", type=Path, required=True)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--results", type=Path)
    a = ap.parse_args()
    a.cells.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    pairs = [json.loads(p.read_text()) for p in sorted((a.table_out / "pairs").glob("*.json"))]
    flags = flagged(a.readings)
    bundles = {p["policy"]: p["bundle"] for p in pairs}
    matched = {(pol, look): matched_cell(b, look, flags[look][0], a.cells, a.episodes)
               for look in sorted(flags) if any(p["domain"] == look for p in pairs) for pol, b in bundles.items()}
    table = summarize(pairs, headline=PER_POLICY)
    comp = composite(table["pairs"], table["lodo_predictions"], matched)
    h = table["headline"]
    keys = ("pearson", "spearman_within", "mmrv", "mmrv_pooled", "lodo_within_10")
    print(f"{len(pairs)} pairs; flagged {dict((k, v[1]) for k, v in flags.items())}")
    print("headline:  " + ", ".join(f"{k} {h[k]}" for k in keys))
    print("composite: " + ", ".join(f"{k} {comp[k]}" for k in keys))
    for q in comp["predictions"]:
        if q["metric"] == "matched_camera":
            print(f"  {q['policy']:<24} {q['domain']:<16} matched {q['predicted']:.2f} measured {q['measured']:.2f}")
    if a.results:
        from provenance import git_commit

        write_json(a.results, dict(command="python scripts/check_matched_transfer.py " + " ".join(sys.argv[1:]),
                                   date=time.strftime("%Y-%m-%d"), commit=git_commit(), minutes=(time.time() - t0) / 60,
                                   flagged={k: dict(reading=v[0], outside=v[1]) for k, v in flags.items()},
                                   headline={k: h[k] for k in keys}, composite={k: comp[k] for k in keys},
                                   matched=[dict(policy=p, domain=d, success=m) for (p, d), m in matched.items()],
                                   values=comp["values"], predictions=comp["predictions"]))


if __name__ == "__main__":
    main()
