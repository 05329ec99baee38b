"""``s2r preview``: what the randomizers do, as pictures: a labelled grid, raw tiles, a per-axis sheet."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import cv2
import numpy as np
from s2r.progress import tqdm

from s2r.io import write_json, write_png


@dataclass
class PreviewConfig:
    """Render wrist-camera frames under a randomization profile."""

    out: Path
    """output folder: preview.png, axes.png, tiles/NNN.png, params.json"""
    profile: str = "full"
    """none | light | full | a YAML/JSON profile file"""
    axes: Optional[str] = None
    """comma-separated axes to keep on (texture,lighting,camera,object,dynamics); default all in the profile"""
    num: int = 16
    """tiles in the grid"""
    seed: int = 0
    """tile i is the reset with seed + i"""
    size: int = 128
    """tile size in pixels (the policy sees 64; larger shows more)"""
    sheet: bool = True
    """also write axes.png: one row per axis with that axis alone"""
    sheet_cols: int = 6


def _label(params: dict, seed: int) -> list[str]:
    lines = [f"seed {seed}"]
    t, l, c, o = (params.get(k, {}) for k in ("texture", "lighting", "camera", "object"))
    if t:
        lines.append(f"table {t['table_pattern']}")
    if l:
        lines.append(f"amb {l['ambient']:.2f} {len(l['directional'])}d{len(l['point'])}p{len(l['spot'])}s"
                     + (" sh" if l["shadows"] else ""))
    if c:
        lines.append(f"fov {np.degrees(c['fov_delta']):+.1f} exp {c['exposure']:.2f}" + (f" q{c['jpeg_quality']}" if c["jpeg_quality"] else ""))
    if o:
        lines.append(f"dice {o.get('dice_size', 0) * 1000:.0f}mm +{o['distractors']}")
    return lines


def _tile_with_label(img: np.ndarray, lines: list[str], size: int) -> np.ndarray:
    pad = 12 * len(lines) + 4
    canvas = np.full((size + pad, size, 3), 255, np.uint8)
    canvas[:size] = img
    for k, line in enumerate(lines):
        cv2.putText(canvas, line, (3, size + 12 + 12 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.33, (20, 20, 20), 1, cv2.LINE_AA)
    return canvas


def grid(tiles: list[np.ndarray], cols: int, gap: int = 4) -> np.ndarray:
    h, w = max(t.shape[0] for t in tiles), max(t.shape[1] for t in tiles)
    rows = (len(tiles) + cols - 1) // cols
    out = np.full((rows * (h + gap) + gap, cols * (w + gap) + gap, 3), 235, np.uint8)
    for k, t in enumerate(tiles):
        r, c = divmod(k, cols)
        out[gap + r * (h + gap):gap + r * (h + gap) + t.shape[0], gap + c * (w + gap):gap + c * (w + gap) + t.shape[1]] = t
    return out


def preview_env(size: int):
    """One env for the whole preview: the profile and axes change by swapping its randomizer (use_profile), not
    by building another env (a new env costs seconds, a reconfiguration ~0.2 s)."""
    import gymnasium as gym

    import s2r.tasks  # noqa: F401  (registers GraspDice-v1)

    return gym.make("GraspDice-v1", obs_mode="rgb", control_mode="pd_ee_delta_pose", randomization="none",
                    sensor_configs=dict(width=size, height=size))


def use_profile(env, profile: str, axes: Optional[str]) -> None:
    from s2r.randomizers import load_profile

    u = env.unwrapped
    if u.randomizer is not None:
        u.randomizer.on_clear(u)  # what the old set added to the scene goes before the scene does
    u.randomizer = load_profile(profile, axes=axes)
    u._scene = None  # the next reset rebuilds the scene under the new randomizer (its lights, dice, distractors)


def render_frames(env, seeds: list[int], desc: str = "preview"):
    """Wrist frames and sampled parameters for each seed: each tile its own seed's episode, scene included (seeds
    of one block of the object axis's reconfigure_every share a scene, as in training)."""
    from s2r.randomizers import to_jsonable

    u = env.unwrapped
    frames, params = [], []
    for s in tqdm(seeds, desc=desc, leave=False):
        obs, info = env.reset(seed=s)
        frames.append(obs["sensor_data"]["hand_camera"]["rgb"][0].cpu().numpy())
        p = {axis: {k: v[0] for k, v in vals.items()} for axis, vals in info.get("randomization", {}).items()}
        if "object" in p:
            p["object"]["dice_size"] = float(u.dice_sizes[0])
        params.append(to_jsonable(p))
    return frames, params


def run(cfg: PreviewConfig) -> dict:
    from s2r.errors import UserError
    from s2r.randomizers import load_profile

    if cfg.num < 1:
        raise UserError(f"--num {cfg.num}: need at least one tile")
    load_profile(cfg.profile, axes=cfg.axes)  # validate before building anything
    out = Path(cfg.out)
    seeds = [cfg.seed + i for i in range(cfg.num)]
    env = preview_env(cfg.size)
    try:
        use_profile(env, cfg.profile, cfg.axes)
        frames, params = render_frames(env, seeds)
        result = _write_grid(cfg, out, seeds, frames, params)
        if cfg.sheet:
            write_png(out / "axes.png", _sheet(cfg, env))
            result["sheet"] = "axes.png"
    finally:
        env.close()
    write_json(out / "params.json", result)
    return result


def _write_grid(cfg: PreviewConfig, out: Path, seeds: list[int], frames: list, params: list) -> dict:
    for k, f in enumerate(frames):
        write_png(out / "tiles" / f"{k:03d}.png", f)
    cols = int(np.ceil(np.sqrt(cfg.num)))
    labelled = [_tile_with_label(f, _label(p, s), cfg.size) for f, p, s in zip(frames, params, seeds)]
    write_png(out / "preview.png", grid(labelled, cols))
    return dict(profile=cfg.profile, axes=cfg.axes, seed=cfg.seed, size=cfg.size,
                tiles=[dict(file=f"tiles/{k:03d}.png", seed=s, params=p) for k, (s, p) in enumerate(zip(seeds, params))])


def _sheet(cfg: PreviewConfig, env) -> np.ndarray:
    """One row per axis alone (and one with none), the same seeds in every row."""
    from s2r.randomizers import AXES

    rows = []
    sheet_seeds = [cfg.seed + i for i in range(cfg.sheet_cols)]
    for axis in ["none"] + list(AXES):
        if axis == "none":
            use_profile(env, "none", None)
            fr = render_frames(env, sheet_seeds[:1], desc="sheet: none")[0] * cfg.sheet_cols
        else:
            use_profile(env, cfg.profile, axis)
            fr = render_frames(env, sheet_seeds, desc=f"sheet: {axis}")[0]
        label = np.full((cfg.size + 2, 90, 3), 255, np.uint8)
        cv2.putText(label, axis, (4, cfg.size // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (20, 20, 20), 1, cv2.LINE_AA)
        rows.append(np.concatenate([label] + [np.pad(f, ((0, 2), (2, 0), (0, 0)), constant_values=255) for f in fr], 1))
    return np.concatenate(rows, 0)
