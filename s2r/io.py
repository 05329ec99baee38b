"""Atomic writes: a killed run never leaves a half-written checkpoint, report or image behind."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any, Callable

import numpy as np


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path``, fsync it, then rename it over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        write(tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file the permissions open() would
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_bytes(path: str | Path, data: bytes) -> Path:
    return atomic_write(path, lambda p: p.write_bytes(data))


def write_text(path: str | Path, text: str) -> Path:
    return atomic_write(path, lambda p: p.write_text(text))


def write_npz(path: str | Path, arrays: dict[str, np.ndarray]) -> Path:
    """Uncompressed .npz, atomically (demos, the DAgger set's chunks)."""
    def write(p: Path) -> None:
        with open(p, "wb") as f:
            np.savez(f, **arrays)
    return atomic_write(path, write)


def _default(o: Any):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def write_json(path: str | Path, obj: Any) -> Path:
    """Strict JSON (what jq and JSON.parse read): a NaN or an infinity is refused, naming where it is; write
    ``null`` beside a reason instead."""
    try:
        text = json.dumps(obj, indent=2, default=_default, allow_nan=False)
    except ValueError:
        raise ValueError(f"{path}: not strict JSON, a non-finite number at {_first_nonfinite(obj) or '?'}; "
                         "write null and say why") from None
    return write_text(path, text + "\n")


def _first_nonfinite(obj: Any, where: str = "") -> str | None:
    import math

    if isinstance(obj, dict):
        items = obj.items()
    elif isinstance(obj, (list, tuple)):
        items = enumerate(obj)
    elif isinstance(obj, np.ndarray):
        items = enumerate(obj.tolist())
    else:
        v = obj.item() if isinstance(obj, np.generic) else obj
        return where or "the top level" if isinstance(v, float) and not math.isfinite(v) else None
    for k, v in items:
        hit = _first_nonfinite(v, f"{where}.{k}" if where else str(k))
        if hit:
            return hit
    return None


def write_png(path: str | Path, rgb: np.ndarray) -> Path:
    """Write an RGB (or grey) uint8 image as PNG."""
    import cv2

    img = rgb[..., ::-1] if rgb.ndim == 3 and rgb.shape[2] == 3 else rgb
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img))
    if not ok:
        raise RuntimeError(f"could not encode {path}")
    return write_bytes(path, buf.tobytes())


def savefig(fig, path: str | Path, dpi: int = 110, tight: bool = True) -> Path:
    """Save a matplotlib figure atomically as PNG (``tight``: trim to the drawn area, one more layout pass)."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight" if tight else None)
    return write_bytes(path, buf.getvalue())
