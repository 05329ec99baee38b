"""Check AD: does a simulator with the camera mounted as a depth log reads it give a camera look's success?

A depth log shows the wrist camera's two tilts and its move along the view (s2r.deploy.mount, read on the eight
camera looks' logs in ``results/mount_2026-12-24.json``). For each bundle and each camera look, the bundle runs
closed loop under its training profile with the camera mounted at that look's reading, by the command
`s2r replay`'s report gives (`s2r eval --camera-mount TILT_X TILT_Y ALONG_M`): what a plane cannot show (the turn
about the view, the move across it) is drawn as training drew it. That success is set beside the look's measured
one (the transfer tables' pairs) and beside the bundle's success under its training profile (no camera
information at all). One cell at a time, each an `s2r eval` JSON skipped when it exists: a killed run resumes.

    python scripts/check_matched_camera.py --bundles B1 B2 ... --out DIR [--episodes 100] [--measure LOOK ...]
    python scripts/check_matched_camera.py --bundles ... --out DIR --summary results/check_ad_2026-12-24.json

``--measure`` also runs those looks themselves closed loop (``B__LOOK__closed.json``): a bundle made again checks
it is the table's bundle by them, and a new bundle gets its measured successes (which the summary then prefers to
the tables'). ``--across`` is check AE: the readings of ``results/mount_across_2026-12-24.json``, the move across
the view included (`--camera-across`, from the dice of the logs' grasps), in cells ``B__LOOK__across.json``; its
summary takes ``--against here`` (the --measure cells in place of the tables' successes).
``--oracle 5`` / ``--oracle 6`` (post hoc, a diagnosis, not a method) mount the camera at the look file's own
centres instead of the readings, the turn about the view drawn as training draws it (5) or at its centre too (6),
in cells ``B__LOOK__oracle5.json`` / ``__oracle6.json``: how much of a miss is the reading, the unread turn, or a
look being a range of mounts where the emulation is one.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

from check_camera_emulation import CAMERA_LOOKS, check_parser, composite, measured, write_outcome  # noqa: E402

MOUNT = ROOT / "results" / "mount_2026-12-24.json"
MOUNT_ACROSS = ROOT / "results" / "mount_across_2026-12-24.json"
SEED = 2000000
"""the transfer tables' episode seeds (s2r.config.SEEDS.test.start): the same episodes but for the camera"""


def readings(across: bool = False) -> dict:
    """look -> its depth logs' mean mount reading (tilt x, tilt y, along the view[, across x, across y])."""
    return {Path(d["domain"]).stem: d["mean"] for d in json.loads((MOUNT_ACROSS if across else MOUNT).read_text())[
        "domains"] if Path(d["domain"]).stem in CAMERA_LOOKS}


def cell_args(look: str, across: bool = False) -> list[str]:
    """The `s2r eval` flags of one cell: a camera look's mount, or the training profile itself."""
    if look == "training_look":
        return []
    m = readings(across)[look]
    flags = ["--camera-mount", f"{m[0]:.4f}", f"{m[1]:.4f}", f"{m[2]:.4f}"]
    return flags + (["--camera-across", f"{m[3]:.4f}", f"{m[4]:.4f}"] if across else [])


def _cell(out: Path, bundle: str, look: str, tag: str) -> Path:
    """A cell's JSON: ``tag`` is "" (AD's three numbers), "across" (AE) or "oracle5" / "oracle6"."""
    return out / f"{bundle}__{look}{'__' + tag if tag and look != 'training_look' else ''}.json"


def look_file(look: str) -> Path:
    own = ROOT / "randomizers" / "domains" / f"{look}.yaml"
    return own if own.exists() else ROOT / "randomizers" / "domains" / "camera_set" / f"{look}.yaml"


def oracle_profile(look: str, dof: int, out: Path) -> Path:
    """A profile file: ``full`` with the camera fixed at ``look``'s centres (5: the turn about the view as training
    draws it; 6: at its centre too)."""
    from s2r.randomizers.profiles import resolve

    cam = resolve(str(look_file(look)))[1]["camera"]
    mid = {k: [(lo + hi) / 2 for lo, hi in [cam[k]] * 3] for k in ("offset_xyz", "offset_rpy")}
    roll = {"fixed": mid["offset_rpy"][2]} if dof == 6 else [-0.05, 0.05]
    prof = dict(name=f"{look} at its centres ({dof})", base="full", camera=dict(
        offset_xyz={"per_axis": [{"fixed": v} for v in mid["offset_xyz"]]},
        offset_rpy={"per_axis": [{"fixed": mid["offset_rpy"][0]}, {"fixed": mid["offset_rpy"][1]}, roll]}))
    path = out / "oracle" / f"{look}_{dof}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(prof))
    return path


def run_cell(bundle: Path, path: Path, flags: list[str], episodes: int) -> None:
    if path.exists():
        return
    cmd = [sys.executable, "-m", "s2r", "eval", "--policy", str(bundle), "--episodes", str(episodes),
           "--seed", str(SEED), "--num-envs", "2", "--out", str(path), *flags]
    print(" ".join(cmd[2:]), flush=True)
    subprocess.run(cmd, check=True)


def run_bundle(bundle: Path, out: Path, episodes: int, measure: list[str], tag: str = "") -> None:
    for look in measure:  # first: a bundle made again that is not the table's is not worth the rest
        run_cell(bundle, out / f"{bundle.name}__{look}__closed.json", ["--profile", str(look_file(look))], episodes)
    if tag.startswith("oracle"):
        for look in CAMERA_LOOKS:
            run_cell(bundle, _cell(out, bundle.name, look, tag),
                     ["--profile", str(oracle_profile(look, int(tag[-1]), out))], episodes)
        return
    for look in ("training_look", *CAMERA_LOOKS):
        run_cell(bundle, _cell(out, bundle.name, look, tag), cell_args(look, tag == "across"), episodes)


def _rate(path: Path) -> float:
    return json.loads(path.read_text())["success_rate"]


def per_bundle(b: Path, out: Path, meas: dict, tag: str = "", here: bool = False) -> tuple[list, dict]:
    """One bundle's comparison, against the tables' successes or (``here``) the looks' closed loop measured here."""
    from scipy.stats import spearmanr

    emu = {look: _rate(_cell(out, b.name, look, tag)) for look in CAMERA_LOOKS
           if _cell(out, b.name, look, tag).exists()}
    base = _rate(out / f"{b.name}__training_look.json") if (out / f"{b.name}__training_look.json").exists() else None
    closed = {c: _rate(out / f"{b.name}__{c}__closed.json") for c in CAMERA_LOOKS
              if (out / f"{b.name}__{c}__closed.json").exists()}
    if here:  # the looks' closed loop measured here in place of the tables' (the composite's other looks stay)
        meas = {**meas, **{(b.name, c): v for c, v in closed.items()}}
    looks = [c for c in CAMERA_LOOKS if c in emu and (b.name, c) in meas]
    mounts = readings(tag == "across") if not tag.startswith("oracle") else {}
    rows = [dict(policy=b.name, look=c, emulated=emu[c], measured=meas[(b.name, c)], mount=mounts.get(c, tag),
                 **(dict(measured_here=True) if here else {})) for c in looks]
    e, m = np.array([emu[c] for c in looks]), np.array([meas[(b.name, c)] for c in looks])
    tables = measured()
    repro = {c: dict(here=v, table=tables.get((b.name, c))) for c, v in closed.items()}
    return rows, dict(
        looks=len(looks), training_look=base, mean_error=float(np.mean(e - m)) if looks else None,
        mean_abs_error=float(np.mean(np.abs(e - m))) if looks else None,
        within_10=int(np.sum(np.abs(e - m) <= 0.10 + 1e-9)),
        training_look_mean_abs_error=float(np.mean(np.abs(base - m))) if looks and base is not None else None,
        spearman=float(spearmanr(e, m)[0]) if len(looks) > 2 else None,
        composite=composite(b.name, emu, meas), reproduced=repro or None)


def summary(bundles: list[Path], out: Path, tag: str = "", here: bool = False) -> dict:
    meas, rows, per = measured(), [], {}
    for b in bundles:
        r, per[b.name] = per_bundle(b, out, meas, tag, here)
        rows += r
    err = np.array([r["emulated"] - r["measured"] for r in rows])
    pearson = float(np.corrcoef([r["emulated"] for r in rows], [r["measured"] for r in rows])[0, 1]) \
        if len(rows) > 2 else None
    return dict(pairs=len(rows), within_10=int(np.sum(np.abs(err) <= 0.10 + 1e-9)), pearson=pearson,
                mean_error=float(err.mean()) if len(err) else None,
                mean_abs_error=float(np.abs(err).mean()) if len(err) else None, per_policy=per, rows=rows)


def main() -> None:
    ap = check_parser(__doc__)
    ap.add_argument("--measure", nargs="*", default=[], help="looks to run closed loop too (a bundle made again)")
    ap.add_argument("--across", action="store_true", help="check AE: the move across the view too")
    ap.add_argument("--against", choices=("tables", "here"), default="tables",
                    help="the summary's measured successes: the transfer tables' (AD) or the --measure cells (AE)")
    ap.add_argument("--oracle", type=int, choices=(5, 6), default=0,
                    help="post hoc: the camera at the look file's centres (5: roll drawn; 6: roll at its centre)")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    tag = f"oracle{a.oracle}" if a.oracle else "across" if a.across else ""
    if a.summary is None:
        for b in a.bundles:
            run_bundle(b, a.out, a.episodes, a.measure, tag)
        return
    write_outcome(a.summary, summary(a.bundles, a.out, tag, a.against == "here"))


if __name__ == "__main__":
    main()
