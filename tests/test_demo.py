"""Smoke test of `make demo`'s pipeline at the smallest scale: every step runs and leaves its results."""

import json
import subprocess
import sys

import pytest

from conftest import ROOT


@pytest.mark.heavy
def test_demo_pipeline_smoke(tmp_path):
    out = tmp_path / "demo"
    r = subprocess.run([sys.executable, "-m", "s2r.demo", "--smoke", "--out", str(out)], capture_output=True,
                       text=True, cwd=ROOT, timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    assert "This is a DEMO run" in r.stdout and "s2r train --run-dir runs/full" in r.stdout
    for f in ("preview/preview.png", "preview/params.json", "demos/demos.h5", "train/metrics.csv",
              "train/checkpoints/latest.pt", "eval.json", "bundle/policy.pt", "bundle/policy.json", "sim.mcap",
              "replay_sim/report.json", "replay_sim/report.md", "replay_sim/replay.rrd", "replay_sim/foxglove_layout.json"):
        assert (out / f).exists(), f
    rep = json.loads((out / "replay_sim" / "report.json").read_text())
    assert rep["frames"] > 0
    assert len(list((out / "video").glob("episode_*.mp4"))) == 1 and "watch: " in r.stdout
    if (ROOT / "s2r" / "pretrained" / "gen3_grasp_dice" / "policy.json").exists():  # the recipe's policy, shipped
        ev = json.loads((out / "pretrained_eval.json").read_text())
        assert ev["episodes"] == 2 and len(list((out / "video_pretrained").glob("episode_*.mp4"))) == 2
        assert json.loads((out / "replay_sim" / "report.json").read_text())["policy"].endswith("gen3_grasp_dice")
