"""Check AA's re-aimed score (docs/decisions.md, 2026-12-24 night): the headline asked again on a log's frames shifted
as a whole by the offset that best explains the policy's disagreement with the logged commands.

    python scripts/check_reaim.py capture --log LOG.mcap --out CAPDIR      # the frames as the replay decodes them
    python scripts/check_reaim.py score --bundle B --k K --caps CAPDIR... --out OUT.json   # resumable look by look

A development script: the replay does not compute this score (yet). ``capture`` runs ``s2r replay`` on the log and
keeps the frames, states, logged actions and times the virtual loop is given; ``score`` hill-climbs the offset per
look and writes, per look, the offset, the plain criterion before and after, and the headline's components (late
and early TTA-graded pad misses, TTA premature closes) at (0, 0) and at the offset.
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

STEPS = (4, 2, 1)
"""the hill climb's steps in pixels, coarse to fine"""


def capture(log: Path, out: Path, bundle: Path) -> None:
    """The log's frames, states, lags, times and logged actions as the replay keeps them for the virtual loop."""
    from s2r.deploy import replayer as R
    from s2r.deploy.replay import ReplayConfig, run as replay

    orig, dump = R.Replayer._virtual_loop, {}

    def keep(self, acc, logged_rows):
        imgs, states, lags = (np.concatenate(x) for x in zip(*acc.kept))
        dump.update(imgs=imgs, states=states, lags=lags, times=np.asarray(acc.times[:len(imgs)], np.int64),
                    L=logged_rows[:len(imgs)].copy())
        return orig(self, acc, logged_rows)

    R.Replayer._virtual_loop = keep
    replay(ReplayConfig(policy=bundle, mcap=log, out=out, figures=False, copy_camera=False, tta=False))
    np.savez_compressed(out / "frames.npz", **dump)
    print(json.dumps(dict(out=str(out), frames=int(len(dump["imgs"])))))


def shifted(imgs: np.ndarray, du: int, dv: int) -> np.ndarray:
    """Frames moved right by du and down by dv pixels, edge pixels repeated."""
    h, w = imgs.shape[1:3]
    ys, xs = np.clip(np.arange(h) - dv, 0, h - 1), np.clip(np.arange(w) - du, 0, w - 1)
    return np.ascontiguousarray(imgs[:, ys][:, :, xs])


def score_look(policy, cap: Path, k: int) -> dict:
    import torch

    from s2r import contract
    from s2r.gap.metrics import TTA_VIEWS, open_loop_agreement, pad_error_ratio, slide_frames, tta_views

    d = np.load(cap / "frames.npz")
    imgs, st, L, lags, t = d["imgs"], d["states"], d["L"], d["lags"], d["times"]
    ok = np.isfinite(L).all(1) & (lags >= 0)
    qw = contract.STATE.index("tcp_pose.qw")
    quat = st[:, qw:qw + 4].astype(np.float64)[ok]
    slide = slide_frames(L[:, -1])
    late, opened = (slide | (L[:, -1] < 0))[ok], ((L[:, -1] > 0) & ~slide)[ok]
    S, scale = torch.from_numpy(st), np.asarray(policy.meta["action"]["scale_from_normalized"], np.float32)

    def act(im):
        with torch.no_grad(), torch.jit.optimized_execution(False):
            return policy.module.features_and_action(torch.from_numpy(im), S)[1].numpy()

    seen = {}

    def criterion(s):  # the phase mix of the plain graded pad misses and premature closes
        if s not in seen:
            a = act(shifted(imgs, *s))[ok]
            r = pad_error_ratio(a[:, :3] - L[ok, :3], quat)
            g = np.where((np.sign(a[:, -1]) != np.sign(L[ok, -1])) | (r > 2), 1.0, np.where(r > 1, 0.5, 0.0))
            pre = ((a[:, -1] < 0) & opened).sum() / max(1, opened.sum())
            seen[s] = float(((7 - k) * g[late].mean() + k * g[~late].mean()) / 5 + 2 * pre)
        return seen[s]

    cur = (0, 0)
    for step in STEPS:
        while True:
            best = min(((cur[0] + a * step, cur[1] + b * step) for a in (-1, 0, 1) for b in (-1, 0, 1)), key=criterion)
            if criterion(best) >= criterion(cur):
                break
            cur = best

    def components(s):
        im = shifted(imgs, *s)
        views = tta_views(im, t)
        a, v = act(im), np.stack([act(views[name]) for name in TTA_VIEWS], 1)
        o = open_loop_agreement(a[ok], L[ok], scale, tcp_quat=quat, views=v[ok])
        return [o["late_tta_graded_pad_miss"], o["early_tta_graded_pad_miss"], o["tta_premature_close_fraction"]]

    return dict(shift=list(cur), evaluations=len(seen), plain0=criterion((0, 0)), plain=criterion(cur),
                full0=components((0, 0)), full=components(cur))


def mix(components: list, k: int) -> float:
    late, early, closes = components
    return ((7 - k) * late + k * early) / 5 + 2 * closes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("capture")
    c.add_argument("--log", type=Path, required=True)
    c.add_argument("--out", type=Path, required=True)
    c.add_argument("--bundle", type=Path, default=ROOT / "s2r" / "pretrained" / "gen3_grasp_dice")
    s = sub.add_parser("score")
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
        if cap.name not in res:
            res[cap.name] = dict(score_look(policy, cap, args.k), k=args.k)
            res[cap.name]["reaimed"] = mix(res[cap.name]["full"], args.k)
            write_json(args.out, res)
        print(args.bundle.name, cap.name, res[cap.name]["shift"], round(res[cap.name]["reaimed"], 4), flush=True)


if __name__ == "__main__":
    main()
