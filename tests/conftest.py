import os
import subprocess
import sys
from pathlib import Path

import pytest

os.environ.setdefault("XDG_RUNTIME_DIR", f"/tmp/xdg-runtime-{os.getuid()}")
os.makedirs(os.environ["XDG_RUNTIME_DIR"], exist_ok=True)

ROOT = Path(__file__).resolve().parents[1]
SHARED_MCAP = ROOT.parent / "shared" / "data" / "mcap"


def run_cli(*args: str, timeout: float = 600, env: dict | None = None) -> subprocess.CompletedProcess:
    """Run the installed ``s2r`` command as a user would, capturing its output."""
    return subprocess.run([sys.executable, "-m", "s2r", *args], capture_output=True, text=True, timeout=timeout,
                          cwd=ROOT, env={**os.environ, **(env or {})})


@pytest.fixture(scope="session")
def shared_mcap() -> Path:
    if not SHARED_MCAP.is_dir():
        pytest.skip(f"real MCAP logs not present at {SHARED_MCAP}")
    return SHARED_MCAP


def make_checkpoint(path: Path, seed: int = 0, **cfg_overrides) -> Path:
    """A checkpoint in s2r train's format, with freshly initialized weights (no training needed)."""
    import torch

    from s2r.envs.wrappers import ACTION_LAYOUT, PRIV_LAYOUT, STATE_LAYOUT
    from s2r.train.common import rng_state, save_checkpoint
    from s2r.train.config import TrainConfig, to_dict
    from s2r.train.ppo import build_agent

    class Box:
        def __init__(self, *shape):
            self.shape = shape

    cfg = TrainConfig(run_dir=path.parent, **cfg_overrides)
    torch.manual_seed(seed)
    space = dict(rgb=Box(cfg.image_size, cfg.image_size, 3), state=Box(len(STATE_LAYOUT)), priv=Box(len(PRIV_LAYOUT)),
                 expert=Box(len(ACTION_LAYOUT)))
    agent = build_agent(cfg, space)
    save_checkpoint(path, dict(model=agent.state_dict(), optimizer={}, update=0, global_step=0, rng=rng_state(),
                               adr=None, best=-1.0, config=to_dict(cfg), wall_time=0.0,
                               obs_space={k: list(v.shape) for k, v in space.items()}, eval_success_rate=None))
    return path


@pytest.fixture(scope="session")
def bundle(tmp_path_factory) -> Path:
    """An exported bundle (TorchScript + ONNX) of a freshly initialized policy, with a small sim reference."""
    d = tmp_path_factory.mktemp("bundle")
    ckpt = make_checkpoint(d / "ckpt.pt")
    r = run_cli("export", "--checkpoint", str(ckpt), "--out", str(d / "bundle"), "--format", "onnx",
                "--reference-episodes", "8")
    assert r.returncode == 0, r.stderr[-3000:]
    return d / "bundle"
