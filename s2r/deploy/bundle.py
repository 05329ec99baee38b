"""Load and validate an exported policy bundle with torch alone (no s2r simulator code, no ManiSkill, no SAPIEN).

    from s2r.deploy import load_policy
    policy = load_policy("runs/demo/bundle")
    action = policy.act(rgb_uint8_hwc, state)      # controller units, see policy.meta["action"]
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

SCHEMA = "s2r.policy/2"
METHODS = ("forward", "features_and_action", "feature_maps", "head", "value_from_maps")
"""what the replay, evaluation and record call on policy.pt (an older export of the same schema may lack some)"""
FILES = ("policy.pt", "policy.json")


class BundleError(ValueError):
    """A bundle that cannot be used: the message names the file and what to do."""


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass
class Policy:
    module: "torch.jit.ScriptModule"  # noqa: F821
    meta: dict
    path: Path
    reference: Optional[dict] = None
    calibration: Optional[dict] = None
    """calibration.json (written by s2r transfer): predicted success from the gap"""

    @property
    def image_shape(self) -> tuple[int, int, int]:
        im = self.meta["observation"]["image"]
        return im["height"], im["width"], im["channels"]

    def act(self, image: np.ndarray, state: Optional[np.ndarray] = None) -> np.ndarray:
        """One frame (H, W, C uint8) or a batch -> actions in controller units."""
        import torch

        img = torch.from_numpy(np.ascontiguousarray(image))
        if img.ndim == 3:
            img = img[None]
        st = self._state(state, img.shape[0])
        with torch.no_grad():
            return self.module(img, st).numpy()

    def _state(self, state, n: int):
        import torch

        dim = self.meta["observation"]["state"]["dim"]
        if state is None:
            return torch.zeros((n, dim))
        st = torch.as_tensor(np.asarray(state, np.float32))
        return st[None] if st.ndim == 1 else st


def check_bundle_files(bundle: Path) -> dict:
    """The bundle's files and policy.json's schema, without torch; returns policy.json."""
    bundle = Path(bundle)
    if not bundle.is_dir():
        raise BundleError(f"bundle {bundle}: not a folder; pass the folder `s2r export --out` wrote")
    for name in FILES:
        if not (bundle / name).is_file():
            raise BundleError(f"bundle {bundle}: {name} is missing; re-run `s2r export`")
    try:
        meta = json.loads((bundle / "policy.json").read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise BundleError(f"bundle {bundle / 'policy.json'}: not valid JSON ({e.msg if hasattr(e, 'msg') else e})") from None
    if not isinstance(meta, dict) or meta.get("schema") != SCHEMA:
        got = meta.get("schema") if isinstance(meta, dict) else None
        raise BundleError(f"bundle {bundle / 'policy.json'}: schema {got!r}, this s2r reads {SCHEMA!r}; "
                          "export the policy again with this version")
    return meta


def load_policy(bundle: str | Path, with_reference: bool = True) -> Policy:
    """Validate a bundle folder (files, schema, checksum, TorchScript) and load it."""
    import torch

    bundle = Path(bundle)
    meta = check_bundle_files(bundle)
    digest = sha256(bundle / "policy.pt")
    if digest != meta.get("policy_sha256"):
        raise BundleError(f"bundle {bundle / 'policy.pt'}: checksum mismatch (sha256 {digest[:12]}... vs "
                          f"{str(meta.get('policy_sha256'))[:12]}... in policy.json); the file was changed or "
                          "truncated, copy the bundle again")
    try:
        module = torch.jit.load(str(bundle / "policy.pt"), map_location="cpu")
    except Exception as e:  # noqa: BLE001 (a foreign or damaged file)
        raise BundleError(f"bundle {bundle / 'policy.pt'}: not a loadable TorchScript module "
                          f"({type(e).__name__}); re-run `s2r export`") from None
    missing = [m for m in METHODS if not hasattr(module, m)]
    if missing:
        raise BundleError(f"bundle {bundle / 'policy.pt'}: made by an older s2r (no {', '.join(missing)}); re-run "
                          "`s2r export` on its checkpoint")
    module.eval()
    ref = None
    if with_reference and (bundle / "sim_reference.npz").is_file():
        try:
            with np.load(bundle / "sim_reference.npz") as z:
                ref = {k: z[k] for k in z.files}
        except Exception as e:  # noqa: BLE001
            raise BundleError(f"bundle {bundle / 'sim_reference.npz'}: unreadable ({type(e).__name__}); "
                              "re-run `s2r export`") from None
    cal = None
    if (bundle / "calibration.json").is_file():
        try:
            cal = json.loads((bundle / "calibration.json").read_text())
        except ValueError:
            raise BundleError(f"bundle {bundle / 'calibration.json'}: not JSON; re-run `s2r transfer` or delete "
                              "it") from None
    return Policy(module=module, meta=meta, path=bundle, reference=ref, calibration=cal)
