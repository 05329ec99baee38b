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
