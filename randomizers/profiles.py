"""Profiles: ``none``, ``light``, ``full`` (the training default), the held-out domains, and YAML/JSON files.

A profile maps each axis to ``off`` or to parameter overrides of that axis's defaults (``full`` is the defaults).
A file may start from a built-in profile with ``base: light`` and override any range:

    base: full
    lighting: {ambient: [0.2, 0.4], shadow_prob: 0.0}
    dynamics: off

A **domain** is such a file with, optionally, a ``name``, a ``description`` and ``render`` settings (the wrist
camera's shader: ``minimal``, the training default, ``default`` or SAPIEN's ray-traced ``rt-fast``); paths in it
(``texture.image_dir``) are relative to the file. The held-out domains s2r ships (``randomizers/domains/*.yaml``,
docs/domains.md) are looks no training profile contains; any ``--profile`` takes their name or a file path.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any, Optional

from .axes import AXES
from .core import ProfileError, RandomizerSet

DOMAIN_DIR = Path(__file__).resolve().parent / "domains"
"""the held-out domains shipped with s2r, one YAML file each (their photographs beside them)"""
SHADERS = ("minimal", "default", "rt-fast")
DOMAIN_KEYS = ("name", "description", "render")

LIGHT = {
    "texture": dict(table_pattern={"choice": ["solid", "noise"]}, floor_pattern={"choice": ["solid"]},
                    color=[0.3, 0.8], roughness=[0.6, 1.0], metallic={"fixed": 0.0}, specular=[0.0, 0.3],
                    robot_grey=[0.7, 0.9], robot_tint=[-0.02, 0.02]),
    "lighting": dict(ambient=[0.25, 0.45], ambient_tint=[0.95, 1.05], directional_count={"choice": [1]},
                     point_count={"choice": [0]}, spot_count={"choice": [0]}, elevation=[1.0, 1.5],
                     temperature=[4500.0, 6500.0], directional_intensity=[0.6, 1.2], shadow_prob=0.0),
    "camera": dict(offset_xyz=[-0.003, 0.003], offset_rpy=[-0.015, 0.015], fov_delta=[-0.017, 0.017],
                   exposure={"loguniform": [0.9, 1.1]}, gamma=[0.95, 1.05], white_balance=[0.97, 1.03],
                   noise_std=[0.0, 0.01], blur_sigma={"fixed": 0.0}, jpeg_prob=0.0),
    "object": dict(dice_size=[0.018, 0.022], mass={"loguniform": [0.004, 0.008]}, friction=[0.6, 1.0],
                   inverted_prob=0.0, body_rgb=[0.8, 1.0], pip_rgb=[0.0, 0.15], distractors={"choice": [0, 1]}),
    "dynamics": dict(stiffness_scale={"loguniform": [0.9, 1.1]}, damping_scale={"loguniform": [0.9, 1.1]},
                     joint_friction=[0.0, 0.02], gripper_force_scale=[0.9, 1.1], action_noise_std=[0.0, 0.01],
                     latency_prob={"fixed": 0.0}),
}
PROFILES: dict[str, dict[str, Any]] = {
    "none": {axis: "off" for axis in AXES},
    "light": LIGHT,
    "full": {axis: {} for axis in AXES},
}


def profile_names() -> list[str]:
    return list(PROFILES)


def domain_names() -> list[str]:
    """The held-out domains shipped with s2r (``--profile NAME``)."""
    return sorted(f.stem for f in DOMAIN_DIR.glob("*.yaml"))


def domain_path(name: str) -> Path:
    return DOMAIN_DIR / f"{name}.yaml"


def _render(name: str, render) -> dict:
    """A domain's render settings, validated: {"shader": one of SHADERS}."""
    if render is None:
        return {}
    if not isinstance(render, dict) or set(render) - {"shader"}:
        raise ProfileError(f"{name}: render takes only 'shader' (one of {', '.join(SHADERS)})")
    if "shader" in render and render["shader"] not in SHADERS:
        raise ProfileError(f"{name}: render.shader {render['shader']!r} is unknown; use one of {', '.join(SHADERS)}")
    return dict(render)


def _relative_paths(data: dict, folder: Path) -> None:
    """A file's image_dir is relative to the file, so a domain folder can be moved or shared whole."""
    tex = data.get("texture")
    if isinstance(tex, dict) and isinstance(tex.get("image_dir"), str) and tex["image_dir"] \
            and not Path(tex["image_dir"]).is_absolute():
        tex["image_dir"] = str((folder / tex["image_dir"]).resolve())


def _read_file(path: Path) -> dict:
    if not path.is_file():
        raise ProfileError(f"profile {path}: no such file; use none, light, full or a .yaml/.json file")
    text = path.read_text()
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            import yaml

            data = yaml.safe_load(text)
    except Exception as e:  # noqa: BLE001 (any parse error is the user's file)
        raise ProfileError(f"profile {path}: cannot parse ({str(e).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise ProfileError(f"profile {path}: expected a mapping of axis -> settings")
    return data


def resolve(profile: str | dict) -> tuple[str, dict, dict]:
    """A profile name, domain name, file or dict -> (name, axis -> 'off' | overrides, render settings)."""
    if isinstance(profile, dict):
        data, name = copy.deepcopy(profile), str(profile.get("name") or "custom")
    elif profile in PROFILES:
        return profile, copy.deepcopy(PROFILES[profile]), {}
    else:
        path = domain_path(profile) if profile in domain_names() else Path(profile)
        if path.suffix.lower() not in (".yaml", ".yml", ".json"):
            raise ProfileError(f"profile {profile!r}: unknown; use none, light, full, a domain "
                               f"({', '.join(domain_names())}) or a .yaml/.json file")
        data = _read_file(path)
        name = profile if profile in domain_names() else str(data.get("name") or path)
        _relative_paths(data, path.parent)
    render = _render(name, data.pop("render", None))
    for k in ("name", "description"):
        data.pop(k, None)
    base = data.pop("base", "full")
    if base not in PROFILES:
        raise ProfileError(f"{name}: base {base!r} is not a built-in profile ({', '.join(PROFILES)})")
    out = copy.deepcopy(PROFILES[base])
    for axis, settings in data.items():
        if axis not in AXES:
            raise ProfileError(f"{name}: unknown axis {axis!r}; known: {', '.join(AXES)}")
        if settings in ("off", False, None):
            out[axis] = "off"
        elif settings in ("on", True):
            out[axis] = out[axis] if isinstance(out[axis], dict) else {}
        elif isinstance(settings, dict):
            merged = dict(out[axis]) if isinstance(out[axis], dict) else {}
            merged.update(settings)
            out[axis] = merged
        else:
            raise ProfileError(f"{name}: {axis} must be 'off', 'on' or a mapping of parameters")
    return name, out, render


def parse_axes(axes: Optional[str | list[str]]) -> Optional[list[str]]:
    if axes is None or axes == "" or axes == "all":
        return None
    names = [a.strip() for a in (axes.split(",") if isinstance(axes, str) else axes) if a.strip()]
    for a in names:
        if a not in AXES:
            raise ProfileError(f"--axes: unknown axis {a!r}; known: {', '.join(AXES)}")
    return names


def load_profile(profile: str | dict = "full", axes: Optional[str | list[str]] = None) -> RandomizerSet:
    """Build the randomizers of a profile; ``axes`` keeps only those axes on (the rest off)."""
    name, settings, render = resolve(profile)
    keep = parse_axes(axes)
    set_ = RandomizerSet(profile_name=name, render=render)
    for axis, cls in AXES.items():
        s = settings.get(axis, "off")
        on = s != "off" and (keep is None or axis in keep)
        set_.axes.append(cls(s if isinstance(s, dict) else {}, enabled=on))
    return set_


NOMINAL_CAMERA = dict(offset_xyz={"fixed": 0.0}, offset_rpy={"fixed": 0.0}, fov_delta={"fixed": 0.0},
                      exposure={"fixed": 1.0}, gamma={"fixed": 1.0}, white_balance={"fixed": 1.0},
                      noise_std={"fixed": 0.0}, blur_sigma={"fixed": 0.0}, jpeg_prob=0.0)
"""the camera axis at its calibration: what a profile with the camera off renders (the sensor model an identity)"""


def with_mount(profile: str | dict, tilt_rad: tuple[float, float], along_view_m: float,
               across_view_m: tuple[float, float] | None = None, se: tuple | None = None) -> dict:
    """``profile`` with its wrist camera mounted as a depth log reads it (s2r.deploy.mount): the turn about the optical
    x and y axes and the move along the view at the reading, and the move across the view where it was read
    (``across_view_m``, from the dice of the log's grasps); what stays unread (the turn about the view axis, the move
    across it without a reading) and the sensor model drawn as ``profile`` draws them (at the calibration where its
    camera axis is off). With ``se`` (the reading's standard errors, tilt x, tilt y, along[, across x, across y]) each
    read number is drawn per episode uniformly within +-sqrt(3) se of it (a uniform of that standard deviation), so the
    success is the mean over what the mount may be; without it, fixed. The same seeds give the same episodes as
    ``profile`` but for those numbers."""
    name, out, render = resolve(profile)
    cam = dict(out["camera"]) if isinstance(out["camera"], dict) else dict(NOMINAL_CAMERA)
    ranges = AXES["camera"](cam).ranges

    def parts(key: str) -> list:
        r = ranges[key]
        return [p.to_spec() for p in r.parts] if r.dist == "per_axis" else [r.to_spec()] * 3

    def read(value: float, k: int):
        half = 3 ** 0.5 * float(se[k]) if se is not None and len(se) > k and se[k] else 0.0
        return [float(value) - half, float(value) + half] if half > 0 else {"fixed": float(value)}

    xyz, rpy = parts("offset_xyz"), parts("offset_rpy")
    if across_view_m is not None:
        xyz[:2] = [read(across_view_m[0], 3), read(across_view_m[1], 4)]
    cam["offset_rpy"] = {"per_axis": [read(tilt_rad[0], 0), read(tilt_rad[1], 1), rpy[2]]}
    cam["offset_xyz"] = {"per_axis": [xyz[0], xyz[1], read(along_view_m, 2)]}
    across = "" if across_view_m is None else \
        f", across {across_view_m[0] * 1000:+.1f} / {across_view_m[1] * 1000:+.1f} mm"
    return dict(out, camera=cam, render=render,
                name=f"{name}, camera mount {tilt_rad[0]:+.3f} / {tilt_rad[1]:+.3f} rad, {along_view_m * 1000:+.1f} mm"
                     f"{across}{' (drawn within its standard errors)' if se is not None else ''}")
