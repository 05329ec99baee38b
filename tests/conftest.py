import os
import subprocess
import sys
from pathlib import Path

import pytest

os.environ.setdefault("XDG_RUNTIME_DIR", f"/tmp/xdg-runtime-{os.getuid()}")
os.makedirs(os.environ["XDG_RUNTIME_DIR"], exist_ok=True)

ROOT = Path(__file__).resolve().parents[1]
SHARED_MCAP = ROOT.parent / "shared" / "data" / "mcap"


def pytest_collection_modifyitems(items):
    """The tests marked heavy (pyproject.toml says which) first: under `make test`'s parallel workers the last long
    test to start decides when the suite ends (docs/decisions.md, 2026-12-23)."""
    items.sort(key=lambda item: item.get_closest_marker("heavy") is None)


def run_cli(*args: str, timeout: float = 600, env: dict | None = None) -> subprocess.CompletedProcess:
    """Run the installed ``s2r`` command as a user would, capturing its output."""
    return subprocess.run([sys.executable, "-m", "s2r", *args], capture_output=True, text=True, timeout=timeout,
                          cwd=ROOT, env={**os.environ, **(env or {})})


@pytest.fixture(scope="session")
def shared_mcap() -> Path:
    if not SHARED_MCAP.is_dir():
        pytest.skip(f"real MCAP logs not present at {SHARED_MCAP}")
    return SHARED_MCAP


def make_checkpoint(path: Path, seed: int = 0, **env_overrides) -> Path:
    from s2r.checkpoint import init_checkpoint
    from s2r.config import EnvConfig

    return init_checkpoint(path, seed, env=EnvConfig(**env_overrides))


@pytest.fixture(scope="session")
def bundle(tmp_path_factory) -> Path:
    """An exported bundle (TorchScript + ONNX) of a freshly initialized policy, with a small sim reference."""
    d = tmp_path_factory.mktemp("bundle")
    ckpt = make_checkpoint(d / "ckpt.pt")
    r = run_cli("export", "--checkpoint", str(ckpt), "--out", str(d / "bundle"), "--format", "onnx",
                "--reference-episodes", "8")
    assert r.returncode == 0, r.stderr[-3000:]
    return d / "bundle"
