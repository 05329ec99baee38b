"""Check AF: on cameras each at one mount, does the matched camera predict the closed loop, as a point and as drawn
within the reading's standard errors?

For each single-mount look of ``randomizers/domains/fixed_mounts`` (read by `scripts/check_mount.py` from 10 expert
episodes with depth: ``results/mount_fixed_2026-12-24.json``) and each bundle, three cells of 100 episodes on the
tables' seeds: the look itself closed loop, the bundle under its training profile with the camera at the mean
reading (`s2r eval --camera-mount ... --camera-across ...`), and the same with each read number drawn within
+-sqrt(3) standard errors of it (`--camera-mount-se`, the errors from the episodes' spread as `s2r replay` computes
them). Each cell is an `s2r eval` JSON, skipped when it exists: a killed run resumes.

    python scripts/check_fixed_mounts.py --bundles B1 B2 ... --out DIR [--episodes 100]
    python scripts/check_fixed_mounts.py --bundles ... --out DIR --summary results/check_af_2026-12-24.json
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

from check_camera_emulation import check_parser, write_outcome  # noqa: E402
from check_matched_camera import _rate, run_cell  # noqa: E402

LOOKS = ROOT / "randomizers" / "domains" / "fixed_mounts"
READINGS = ROOT / "results" / "mount_fixed_2026-12-24.json"
"""check AF's looks' readings (--readings: check AG's looks have their own)"""
KINDS = ("closed", "point", "drawn")


def readings(paths: list[Path]) -> dict:
    """look -> (mean reading [5], standard errors [5]) of its depth log's episodes, from check_mount.py's results."""
    out = {}
    for d in [d for p in paths for d in json.loads(p.read_text())["domains"]]:
        n = d["across_read"]
        out[Path(d["domain"]).stem] = (d["mean"], [s / np.sqrt(n) for s in d["sd"]])
    return out


def flags(look: str, kind: str, reads: dict) -> list[str]:
    if kind == "closed":
        return ["--profile", str(LOOKS / f"{look}.yaml")]
    m, se = reads[look]
    out = ["--camera-mount", *(f"{v:.4f}" for v in m[:3]), "--camera-across", *(f"{v:.4f}" for v in m[3:])]
    return out + (["--camera-mount-se", *(f"{v:.5f}" for v in se)] if kind == "drawn" else [])


def summary(bundles: list[Path], out: Path, reads: dict) -> dict:
    rows = []
    for b in bundles:
        for look in sorted(reads):
            cells = {k: out / f"{b.name}__{look}__{k}.json" for k in KINDS
                     if (out / f"{b.name}__{look}__{k}.json").exists()}
            if {"closed", "point"} <= set(cells):
                rows.append(dict(policy=b.name, look=look, **{k: _rate(p) for k, p in cells.items()}))
    res = dict(pairs=len(rows), rows=rows, per_policy=per_policy(bundles, out, rows))
    for kind in ("point", "drawn"):
        if not rows or any(kind not in r for r in rows):
            continue
        e = np.array([r[kind] - r["closed"] for r in rows])
        res[kind] = dict(within_10=int(np.sum(np.abs(e) <= 0.10 + 1e-9)), mean_error=float(e.mean()),
                         mean_abs_error=float(np.abs(e).mean()),
                         pearson=float(np.corrcoef([r[kind] for r in rows], [r["closed"] for r in rows])[0, 1]))
    base = [res["per_policy"][r["policy"]]["training_look"] for r in rows]
    if rows and None not in base:
        res["baseline_mean_abs_error"] = float(np.mean(np.abs(np.subtract(base, [r["closed"] for r in rows]))))
    return res


def per_policy(bundles: list[Path], out: Path, rows: list[dict]) -> dict:
    """Each bundle's training-look success (the no-camera baseline, ``B__training_look.json`` where it exists) and
    the Spearman rho of its point against its closed loop over its looks."""
    from scipy.stats import spearmanr

    res = {}
    for b in bundles:
        mine = [r for r in rows if r["policy"] == b.name]
        base = out / f"{b.name}__training_look.json"
        res[b.name] = dict(looks=len(mine), training_look=_rate(base) if base.exists() else None,
                           spearman_point=float(spearmanr([r["point"] for r in mine],
                                                          [r["closed"] for r in mine])[0]) if len(mine) > 2 else None)
    return res


def main() -> None:
    ap = check_parser(__doc__)
    ap.add_argument("--readings", type=Path, nargs="+", default=[READINGS],
                    help="check_mount.py's results for the looks (several: their looks together)")
    ap.add_argument("--no-drawn", action="store_true", help="the closed loop and the point only")
    a = ap.parse_args()
    reads = readings(a.readings)
    a.out.mkdir(parents=True, exist_ok=True)
    if a.summary is not None:
        write_outcome(a.summary, summary(a.bundles, a.out, reads))
        return
    for b in a.bundles:
        for look in sorted(reads):
            for kind in KINDS[:2] if a.no_drawn else KINDS:
                run_cell(b, a.out / f"{b.name}__{look}__{kind}.json", flags(look, kind, reads), a.episodes)


if __name__ == "__main__":
    main()
