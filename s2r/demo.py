"""``make demo``: the whole pipeline on its embedded defaults, scaled down to a few minutes on a laptop CPU.

    previews -> scripted demos -> short training (demos, BC, PPO) -> evaluation -> export -> sim MCAP -> replay

Everything lands under runs/demo/. The training here is a demo of the machinery, not the recipe: the full recipe
is `s2r train --run-dir runs/full` (about an hour on 2 cores; see README).
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data" / "mcap"


def step(n: int, total: int, title: str):
    print(f"\n[{n}/{total}] {title}", flush=True)
    return time.time()


def done(t0: float, what: str) -> None:
    print(f"      -> {what}  ({time.time() - t0:.0f} s)", flush=True)


# (demo scale, smoke-test scale) of each step
SCALE = {
    "preview": (16, 2), "demos": (20, 2), "train_steps": (1024, 64), "train_demos": (150, 3), "bc_epochs": (6, 1),
    "eval": (20, 2), "reference": (30, 4), "record": (4, 1),
}


def main(out: Path = ROOT / "runs" / "demo", smoke: bool = False) -> int:
    k = 1 if smoke else 0
    n = {name: v[k] for name, v in SCALE.items()}
    os.environ.setdefault("XDG_RUNTIME_DIR", f"/tmp/xdg-runtime-{os.getuid()}")
    os.makedirs(os.environ["XDG_RUNTIME_DIR"], exist_ok=True)
    from s2r.demos import DemosConfig
    from s2r.demos import run as demos
    from s2r.deploy.replay import ReplayConfig
    from s2r.deploy.replay import run as replay
    from s2r.errors import UserError
    from s2r.export import ExportConfig
    from s2r.export import run as export
    from s2r.preview import PreviewConfig
    from s2r.preview import run as preview
    from s2r.record import RecordConfig
    from s2r.record import run as record
    from s2r.train.config import EvalConfig, TrainConfig
    from s2r.train.evaluate import run as evaluate
    from s2r.train.ppo import run as train

    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    T = 8
    start = time.time()
    print("s2r demo: the pipeline end to end at a small scale (a few minutes). This is a DEMO run: its short "
          "training shows the machinery, not the recipe's success rate.", flush=True)

    t = step(1, T, "randomization previews (profile full)")
    preview(PreviewConfig(out=out / "preview", num=n["preview"], seed=0, sheet_cols=5, sheet=not smoke,
                          size=64 if smoke else 128))
    done(t, f"{out / 'preview' / 'preview.png'}, {out / 'preview' / 'axes.png'}, tiles/, params.json")

    t = step(2, T, "scripted-expert demonstrations (ManiSkill trajectory format)")
    d = demos(DemosConfig(out=out / "demos", episodes=n["demos"], seed=0))
    done(t, f"{d['h5']} + .json, expert success {d['success_rate']:.0%}")

    t = step(3, T, "training: demos -> behaviour cloning -> PPO (scaled down)")
    tr = train(TrainConfig(run_dir=out / "train", total_steps=n["train_steps"], demo_episodes=n["train_demos"],
                           bc_epochs=n["bc_epochs"], num_steps=32 if smoke else 64, eval_episodes=n["eval"],
                           eval_every=4, checkpoint_every=4, time_limit_min=10, tensorboard=not smoke))
    ckpt = out / "train" / "checkpoints" / ("best.pt" if (out / "train" / "checkpoints" / "best.pt").exists() else "latest.pt")
    done(t, f"{out / 'train'} (checkpoints/, metrics.csv, tb/), held-out success {tr['last_eval_success']:.0%}")

    t = step(4, T, "evaluation on 20 held-out seeds")
    ev = evaluate(EvalConfig(out=out / "eval.json", checkpoint=ckpt, episodes=n["eval"]))
    done(t, f"{out / 'eval.json'}: success {ev['success_rate']:.0%}")

    t = step(5, T, "export: TorchScript bundle (+ ONNX) with its metadata and sim reference")
    ex = export(ExportConfig(checkpoint=ckpt, out=out / "bundle", format="onnx", reference_episodes=n["reference"]))
    done(t, f"{out / 'bundle'} (policy.pt {ex['policy_pt_bytes'] / 1e6:.1f} MB, policy.json, sim_reference.npz, policy.onnx)")

    t = step(6, T, "record a simulated wrist-camera log as ROS 2 MCAP")
    rc = record(RecordConfig(out=out / "sim.mcap", episodes=n["record"], seed=100))
    done(t, f"{rc['out']} ({rc['frames']} frames)")

    t = step(7, T, "replay the sim log through the bundle: domain-gap report")
    rp = replay(ReplayConfig(policy=out / "bundle", mcap=out / "sim.mcap", out=out / "replay_sim"))
    done(t, f"{out / 'replay_sim' / 'report.md'} ({rp['frames']} frames)")

    t = step(8, T, f"replay the real logs in {SHARED}")
    if SHARED.is_dir():
        try:
            rr = replay(ReplayConfig(policy=out / "bundle", mcap=SHARED, out=out / "replay_real"))
            rep = json.loads((out / "replay_real" / "report.json").read_text())
            for e in rep["errors"]:
                print(f"      {Path(e['file']).name}: {e['error'].split(': ', 1)[-1]}")
            done(t, f"{out / 'replay_real' / 'report.md'} ({rr['frames']} frames from {rr['files']} logs)")
        except UserError as e:
            print(f"      no real log could be evaluated: {e}")
    else:
        print(f"      {SHARED} is absent: skipped (bring your own log: s2r replay --policy ... --mcap FILE)")

    print(f"\ndemo finished in {(time.time() - start) / 60:.1f} min; results under {out}/")
    print("the full recipe: s2r train --run-dir runs/full   (then: s2r eval --checkpoint runs/full/checkpoints/best.pt "
          "--episodes 100 --seed 1000000 --out runs/full/eval.json)")
    return 0


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description="s2r's pipeline end to end at a small scale")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "demo")
    ap.add_argument("--smoke", action="store_true", help="the smallest scale (the test suite's smoke test)")
    a = ap.parse_args()
    sys.exit(main(a.out, a.smoke))
