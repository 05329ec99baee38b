"""Check AA's re-aimed score (docs/decisions.md, 2026-12-24 night): the headline asked again on a log's frames shifted
as a whole by the offset that best explains the policy's disagreement with the logged commands.

    python scripts/check_reaim.py capture --log LOG.mcap --out CAPDIR      # the frames as the replay decodes them
    python scripts/check_reaim.py score --bundle B --k K --caps CAPDIR... --out OUT.json   # resumable look by look
    python scripts/check_reaim.py split --bundle B --k K --caps CAPDIR... --out OUT.json   # far and near frames apart

The replay computes the same re-aim (``gap.reaim``: s2r.gap.reaim); this script scores captured looks at a given
share. ``capture`` runs ``s2r replay`` on the log and keeps the frames, states, stamps and logged actions the virtual
loop and the re-aim are given; ``score`` re-aims each look and writes the offset, the plain criterion before and
after, and the headline's components (late and early TTA-graded pad misses, TTA premature closes) at (0, 0) and at
the offset.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from s2r.io import write_json  # noqa: E402


def capture(log: Path, out: Path, bundle: Path) -> None:
    """The log's frames, states, stamps and logged actions as the replay keeps them for the virtual loop and the
    re-aim (NaN actions where a frame had none or no joint state)."""
    from s2r.deploy import replayer as R
    from s2r.deploy.replay import ReplayConfig, run as replay

    orig, dump = R.Replayer._kept, {}

    def keep(self, acc, logged_rows):
        kept = orig(self, acc, logged_rows)
        dump.update(zip(("imgs", "states", "times", "L"), kept))
        return kept

    R.Replayer._kept = keep
    replay(ReplayConfig(policy=bundle, mcap=log, out=out, figures=False, copy_camera=False, tta=False))
    np.savez_compressed(out / "frames.npz", **dump)
    print(json.dumps(dict(out=str(out), frames=int(len(dump["imgs"])))))


def load_capture(cap: Path) -> tuple:
    """A capture's frames, states, stamps and logged actions (NaN rows where a frame had none or no joint state)."""
    d = np.load(cap / "frames.npz")
    L = d["L"].copy()
    if "lags" in d:  # a capture from before the replay masked the frames without a joint state itself
        L[d["lags"] < 0] = np.nan
    return d["imgs"], d["states"], d["times"], L


def policy_at(policy, states: np.ndarray):
    """The bundle's action on frames, each at its own state."""
    import torch

    S = torch.from_numpy(states)

    def act(im):
        with torch.no_grad(), torch.jit.optimized_execution(False):
            return policy.module.features_and_action(torch.from_numpy(im), S)[1].numpy()
    return act


def split_look(policy, cap: Path, k: int) -> dict:
    """The re-aim on the log's far and near frames apart (the tcp's height about its median over the frames with a
    logged action): a camera turned on its mount moves near and far things alike, one moved on it moves near ones
    more (about f * t / depth), so a moved camera should re-aim further on the near frames."""
    from s2r import contract
    from s2r.gap.reaim import reaim

    imgs, st, t, L = load_capture(cap)
    scale = np.asarray(policy.meta["action"]["scale_from_normalized"], np.float32)
    z = st[:, contract.STATE.index("tcp_pose.z")]
    med = float(np.median(z[np.isfinite(L).all(1)]))
    out = {}
    for name, m in (("far", z >= med), ("near", z < med)):
        r = reaim(policy_at(policy, st[m]), imgs[m], st[m], L[m], t[m], scale, k)
        out[name] = dict(shift=r["shift_px"], tcp_z_median=float(np.median(z[m])), frames=int(m.sum()))
    return out


def score_look(policy, cap: Path, k: int) -> dict:
    """One look: the re-aim (s2r.gap.reaim) and the headline's components at (0, 0) beside it."""
    from s2r import contract
    from s2r.gap.metrics import TTA_VIEWS, tta_views
    from s2r.gap.reaim import components, reaim

    imgs, st, t, L = load_capture(cap)
    scale = np.asarray(policy.meta["action"]["scale_from_normalized"], np.float32)
    act = policy_at(policy, st)
    r = reaim(act, imgs, st, L, t, scale, k)
    ok, qw = np.isfinite(L).all(1), contract.STATE.index("tcp_pose.qw")
    views = tta_views(imgs, t)
    a, v = act(imgs), np.stack([act(views[name]) for name in TTA_VIEWS], 1)
    full0 = components(a[ok], v[ok], L[ok], st[ok, qw:qw + 4].astype(np.float64), scale)
    return dict(shift=r["shift_px"], evaluations=r["evaluations"], plain0=r["criterion_before"],
                plain=r["criterion_after"], full0=full0,
                full=[r["late_tta_graded_pad_miss"], r["early_tta_graded_pad_miss"], r["tta_premature_close_fraction"]])


def mix(parts: list, k: int) -> float:
    from s2r.gap.calibration import phase_mix

    return phase_mix(*parts, k)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("capture")
    c.add_argument("--log", type=Path, required=True)
    c.add_argument("--out", type=Path, required=True)
    c.add_argument("--bundle", type=Path, default=ROOT / "s2r" / "pretrained" / "gen3_grasp_dice")
    for name in ("score", "split"):
        s = sub.add_parser(name)
        s.add_argument("--bundle", type=Path, required=True)
        s.add_argument("--k", type=int, required=True, help="the policy's approach share (the headline's pick)")
        s.add_argument("--caps", type=Path, nargs="+", required=True, help="capture folders, one a look")
        s.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    if args.cmd == "capture":
        return capture(args.log, args.out, args.bundle)
    import torch

    from s2r.deploy.bundle import load_policy

    torch.set_num_threads(1)
    policy = load_policy(args.bundle, with_reference=False)
    res = json.loads(args.out.read_text()) if args.out.exists() else {}
    for cap in args.caps:
        if args.cmd == "split":
            res.setdefault(cap.name, split_look(policy, cap, args.k))
            write_json(args.out, res)
            print(args.bundle.name, cap.name, res[cap.name], flush=True)
            continue
        if cap.name not in res:
            res[cap.name] = dict(score_look(policy, cap, args.k), k=args.k)
            res[cap.name]["reaimed"] = mix(res[cap.name]["full"], args.k)
            write_json(args.out, res)
        print(args.bundle.name, cap.name, res[cap.name]["shift"], round(res[cap.name]["reaimed"], 4), flush=True)


if __name__ == "__main__":
    main()
