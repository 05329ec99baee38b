"""What every committed result names: the commit it ran at. Imported by the scripts beside it (``python
scripts/X.py`` puts this folder on ``sys.path``)."""

from __future__ import annotations

import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def git_commit() -> str:
    """The short commit of the checkout, with ``+dirty`` when tracked files differ from it (the figure then
    belongs to no commit exactly)."""
    def git(*args: str) -> str:
        return subprocess.run(["git", *args], capture_output=True, text=True, cwd=ROOT).stdout.strip()

    return git("rev-parse", "--short", "HEAD") + ("+dirty" if git("status", "--porcelain", "--untracked-files=no")
                                                  else "")
