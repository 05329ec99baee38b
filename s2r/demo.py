"""``make demo``: the whole pipeline on its embedded defaults, scaled down to a few minutes on a laptop CPU.

    previews -> scripted demos -> short training (demos, BC, PPO) -> evaluation -> export -> sim MCAP -> replay

Each step is the `s2r` command a user would type (printed), run in its own process. Everything lands under
runs/demo/. The training here is a demo of the machinery, not the recipe: the full recipe is
`s2r train --run-dir runs/full` (see README).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data" / "mcap"
PRETRAINED = ROOT / "s2r" / "pretrained" / "gen3_grasp_dice"
"""a trained policy (scripts/make_pretrained.py; its provenance.json says how it was made)"""
FILMED = 5
"""the pretrained bundle's first episodes filmed: enough that one is a grasp (the shipped bundle's first success on
the test seeds is its 4th episode)"""

# (demo scale, smoke-test scale) of each step
SCALE = {
    "preview": (16, 2), "demos": (20, 2), "train_steps": (1024, 64), "train_demos": (150, 3), "bc_epochs": (6, 1),
    "eval": (20, 2), "reference": (30, 4), "record": (4, 1), "pretrained_eval": (50, 2),
}


def s2r(*args: str, allow_fail: bool = False) -> dict:
    """Run one `s2r` command; return the JSON it prints last."""
    print("      $ s2r " + " ".join(args), flush=True)
    r = subprocess.run([sys.executable, "-m", "s2r", *args], capture_output=True, text=True, cwd=ROOT)
    if r.returncode != 0:
        if allow_fail:
            return {"error": r.stderr.strip().splitlines()[-1] if r.stderr.strip() else f"exit {r.returncode}"}
        sys.stderr.write(r.stderr[-3000:])
        raise SystemExit(f"demo: `s2r {args[0]}` failed (exit {r.returncode})")
    lines = [ln for ln in r.stdout.strip().splitlines() if ln.startswith("{")]
    return json.loads(lines[-1]) if lines else {}


def main(out: Path = ROOT / "runs" / "demo", smoke: bool = False) -> int:
    k = 1 if smoke else 0
    n = {name: v[k] for name, v in SCALE.items()}
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    start = time.time()
    print("s2r demo: the pipeline end to end at a small scale. This is a DEMO run: its short training shows the "
          "machinery, not the recipe's success rate; the pretrained bundle (a policy trained for longer) shows "
          "that.", flush=True)
    steps = [
        ("randomization previews (profile full)", ["preview", "--out", str(out / "preview"), "--num", str(n["preview"]),
                                                   "--sheet-cols", "5"] + (["--no-sheet", "--size", "64"] if smoke else [])),
        ("scripted-expert demonstrations (ManiSkill trajectory format)",
         ["demos", "--out", str(out / "demos"), "--episodes", str(n["demos"])]),
        ("training: demos -> behaviour cloning -> PPO (scaled down)",
         ["train", "--run-dir", str(out / "train"), "--total-steps", str(n["train_steps"]), "--demo-episodes",
          str(n["train_demos"]), "--bc-epochs", str(n["bc_epochs"]), "--num-steps", "32" if smoke else "64",
          "--eval-episodes", str(n["eval"]), "--eval-every", "4", "--checkpoint-every", "4", "--time-limit-min", "10"]),
        ("evaluation on held-out seeds, the first episode filmed",
         ["eval", "--checkpoint", str(out / "train" / "checkpoints" / "latest.pt"), "--episodes", str(n["eval"]),
          "--out", str(out / "eval.json"), "--video", str(out / "video"), "--video-episodes", "1"]),
        ("export: TorchScript bundle (+ ONNX), metadata, sim reference",
         ["export", "--checkpoint", str(out / "train" / "checkpoints" / "latest.pt"), "--out", str(out / "bundle"),
          "--format", "onnx", "--reference-episodes", str(n["reference"])]),
        ("record a simulated wrist-camera log as ROS 2 MCAP",
         ["record", "--out", str(out / "sim.mcap"), "--episodes", str(n["record"]), "--seed", "100"]),
    ]
    pre = PRETRAINED if (PRETRAINED / "policy.json").exists() else None
    replayed = pre or out / "bundle"  # a trained encoder's gap numbers mean something; a demo-scale one's do not
    if pre is not None:
        steps.append((f"the pretrained bundle (provenance.json says how it was made): held-out seeds, the first "
                       f"{FILMED} filmed",
                      ["eval", "--policy", str(pre), "--episodes", str(n["pretrained_eval"]), "--out",
                       str(out / "pretrained_eval.json"), "--video", str(out / "video_pretrained"),
                       "--video-episodes", str(FILMED)]))
    steps.append((f"replay the sim log through {'the pretrained' if pre else 'the demo'} bundle: domain-gap report",
                  ["replay", "--policy", str(replayed), "--mcap", str(out / "sim.mcap"), "--out",
                   str(out / "replay_sim"), "--rerun", str(out / "replay_sim" / "replay.rrd")]))
    total = len(steps) + 1
    for i, (title, args) in enumerate(steps, 1):
        print(f"\n[{i}/{total}] {title}", flush=True)
        t = time.time()
        res = s2r(*args)
        print(f"      -> {json.dumps(res)[:300]}  ({time.time() - t:.0f} s)", flush=True)
    print(f"\n[{total}/{total}] replay the real logs in {SHARED}", flush=True)
    if SHARED.is_dir():
        res = s2r("replay", "--policy", str(replayed), "--mcap", str(SHARED), "--out", str(out / "replay_real"),
                  allow_fail=True)
        print(f"      -> {out / 'replay_real' / 'report.md'}: {json.dumps(res)[:300]}", flush=True)
    else:
        print(f"      {SHARED} is absent: skipped (bring your own log: s2r replay --policy ... --mcap FILE)")
    print(f"\ndemo finished in {(time.time() - start) / 60:.1f} min; results under {out}/")
    print(f"watch: {_video(out)}; "
          f"rerun {out / 'replay_sim' / 'replay.rrd'} (the replay); replay.mcap + foxglove_layout.json in "
          f"{out / 'replay_sim'} for Foxglove")
    print("the full recipe: s2r train --run-dir runs/full   (then: s2r eval --checkpoint runs/full/checkpoints/latest.pt "
          "--episodes 100 --seed 2000000 --out runs/full/eval.json)")
    return 0


def _video(out: Path) -> str:
    """The video to watch: a grasp of the pretrained policy if one was filmed, else the demo policy's episode."""
    ev = out / "pretrained_eval.json"
    if ev.exists():
        r = json.loads(ev.read_text())
        for k, ok in enumerate(r["successes"][:FILMED]):
            if ok:
                mp4 = out / "video_pretrained" / f"episode_{r['seed'] + k}.mp4"
                return f"{mp4} (a grasp of the pretrained policy)"
    videos = sorted((out / "video").glob("*.mp4"))
    return f"{videos[0]} (an episode of the demo's policy)" if videos else "(no video)"


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description="s2r's pipeline end to end at a small scale")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "demo")
    ap.add_argument("--smoke", action="store_true", help="the smallest scale (the test suite's smoke test)")
    a = ap.parse_args()
    sys.exit(main(a.out, a.smoke))
