"""SAPIEN's rasterizing shader packs without the BRDF look-up table, so a process's first picture costs milliseconds.

SAPIEN builds a 512x512 BRDF integration table with a compute shader the first time a camera renders. On a GPU that
is instant; on Mesa's lavapipe (the CPU Vulkan driver s2r renders with) it takes 10-12 s of one core in every
process that renders: each CLI command and each of its simulator workers. The table is read in one place only, the
specular image-based-lighting term, as ``environment(R) * (F * lut.x + lut.y)``. s2r's scenes set no environment
map, so ``environment`` is SAPIEN's default black cubemap and the term is 0 whatever the table holds: the packs
written here replace the table's read by zero and drop its binding (SAPIEN then never builds it), and the pixels
are the stock packs' to the bit (``tests/test_task.py`` compares them). A scene that sets an environment map would
need the table: run it with ``S2R_STOCK_SHADERS=1`` (SAPIEN's own packs).

The packs are generated from the installed SAPIEN's own files (nothing of them is kept in this repository) into a
per-user cache keyed by SAPIEN's version and this patch's revision, written atomically.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import tempfile
from pathlib import Path

import sapien

PATCHED = ("minimal", "default")
"""the rasterizing packs that read the table; the others (``rt``, ``point``, ...) are SAPIEN's, linked unchanged"""
_REVISION = "1"
_BINDING = re.compile(r"layout\(set = \w+, binding = \d+\) uniform sampler2D samplerBRDFLUT;\n?")
_READ = re.compile(r"texture\(samplerBRDFLUT, [^;]*?\)\.xy")


def stock_dir() -> Path:
    return Path(sapien.__file__).parent / "vulkan_shader"


def _cache_root() -> Path:
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    key = hashlib.sha1(f"{sapien.__version__}-{_REVISION}".encode()).hexdigest()[:12]
    return base / "s2r" / f"sapien-shaders-{key}"


def _patch(text: str) -> str:
    return _BINDING.sub("", _READ.sub("vec2(0.0)", text))


def _write(root: Path) -> None:
    stock = stock_dir()
    tmp = Path(tempfile.mkdtemp(prefix=root.name + ".", dir=root.parent))
    for entry in stock.iterdir():
        if entry.name in PATCHED:
            shutil.copytree(entry, tmp / entry.name)
            for f in (tmp / entry.name).iterdir():
                if f.suffix in (".frag", ".glsl"):
                    f.write_text(_patch(f.read_text()))
            if any("samplerBRDFLUT" in f.read_text() for f in (tmp / entry.name).glob("*")):
                shutil.rmtree(tmp)
                raise RuntimeError(f"SAPIEN {sapien.__version__}'s {entry.name} pack reads the BRDF table in a "
                                   "way s2r does not know; leaving SAPIEN's own shaders in place")
        else:
            (tmp / entry.name).symlink_to(entry)
    try:
        os.rename(tmp, root)
    except OSError:  # another process wrote it first: theirs is the same
        shutil.rmtree(tmp, ignore_errors=True)


def install() -> Path | None:
    """Point SAPIEN's shader search path at the table-free packs (written on first use); None if not possible."""
    if os.environ.get("S2R_STOCK_SHADERS"):
        return None
    root = _cache_root()
    try:
        if not root.is_dir():
            root.parent.mkdir(parents=True, exist_ok=True)
            _write(root)
    except (OSError, RuntimeError):
        return None  # a read-only home or an unknown SAPIEN: the stock packs still work, only slower to start
    sapien.pysapien.render._internal_set_shader_search_path(str(root))
    return root


def camera_override(shader: str | None) -> dict:
    """The wrist camera's ManiSkill config override for a domain's ``render.shader``: ``minimal`` (the training
    default, {}), ``default``, or ``rt-fast`` (SAPIEN's path tracer, 2 samples, depth 1; on lavapipe ~0.1 s a 64x64
    frame). ManiSkill's own rt-fast asks for the OptiX denoiser, which needs CUDA: here the denoiser is off."""
    if shader in (None, "minimal"):
        return {}
    if shader == "default":
        return {"shader_pack": "default"}
    if shader == "rt-fast":
        from mani_skill.render.shaders import ShaderConfig, rt_texture_names, rt_texture_transforms

        cfg = ShaderConfig(shader_pack="rt", texture_names=rt_texture_names, texture_transforms=rt_texture_transforms,
                           shader_pack_config={"ray_tracing_samples_per_pixel": 2, "ray_tracing_path_depth": 1,
                                               "ray_tracing_denoiser": "none"})
        return {"shader_pack": "rt", "shader_config": cfg}
    raise ValueError(f"unknown shader {shader!r}; use minimal, default or rt-fast")
