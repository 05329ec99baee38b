"""The randomizer core: typed distributions, the per-axis randomizer interface, and the set attached to an env.

A randomizer *samples* its parameters from a seeded per-environment RNG and *applies* them to a running
GraspDice-v1. Everything sampled is kept in ``env.randomizer.last`` and reported in ``info["randomization"]``,
so any frame can be reproduced from its episode seed.
"""

from __future__ import annotations

import contextlib
import copy

import math
import zlib
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np

from s2r.errors import UserError


class ProfileError(ValueError, UserError):
    """A bad profile or range: the message names the key. A UserError, so every command prints it as one line
    and exits 2 wherever it is raised."""


@dataclass
class Range:
    """A distribution over a scalar (or a fixed-size vector): uniform, loguniform, normal (clipped), choice, or one
    distribution per component (``per_axis``, for a vector such as the camera's offset)."""

    dist: str = "uniform"
    low: float = 0.0
    high: float = 0.0
    mean: float = 0.0
    std: float = 0.0
    choices: Optional[list] = None
    parts: Optional[list] = None
    """per_axis: one Range per component, drawn in order"""

    DISTS = ("uniform", "loguniform", "normal", "choice", "fixed", "per_axis")

    def validate(self, key: str) -> None:
        if self.dist not in self.DISTS:
            raise ProfileError(f"{key}: unknown distribution {self.dist!r}; use one of {', '.join(self.DISTS)}")
        if self.dist in ("uniform", "loguniform", "normal") and self.low > self.high:
            raise ProfileError(f"{key}: min {self.low} > max {self.high}")
        if self.dist == "loguniform" and self.low <= 0:
            raise ProfileError(f"{key}: loguniform needs min > 0, got {self.low}")
        if self.dist == "normal" and self.std < 0:
            raise ProfileError(f"{key}: negative std {self.std}")
        if self.dist == "choice" and not self.choices:
            raise ProfileError(f"{key}: choice needs a non-empty list")
        if self.dist == "per_axis" and (not self.parts or any(p.dist not in PER_AXIS for p in self.parts)):
            raise ProfileError(f"{key}: per_axis needs a list of ranges, one per component, each [min, max], "
                               "{loguniform: [min, max]} or {fixed: x}")

    KINDS = ("uniform", "loguniform", "normal", "choice", "fixed", "per_axis")

    @classmethod
    def parse(cls, spec: Any, key: str) -> "Range":
        """``[lo, hi]`` (uniform), ``{uniform|loguniform: [lo, hi]}``, ``{normal: [mean, std], clip: [lo, hi]}``,
        ``{choice: [...]}``, ``{fixed: x}``, ``{per_axis: [spec, spec, ...]}`` (a vector's components each from its own
        spec). A bare number is refused: this parameter is sampled, say how."""
        try:
            if isinstance(spec, Range):
                r = spec
            elif isinstance(spec, (bool, int, float)):
                raise ProfileError(f"{key}: expected a range, got the single number {spec!r}; write [min, max], "
                                   f"{{loguniform: [min, max]}}, {{choice: [...]}} or {{fixed: {spec!r}}}")
            elif isinstance(spec, (list, tuple)) and len(spec) == 2 and all(isinstance(v, (int, float)) for v in spec):
                r = cls("uniform", float(spec[0]), float(spec[1]))
            elif isinstance(spec, dict) and len(set(spec) & set(cls.KINDS)) == 1:
                extra = set(spec) - set(cls.KINDS) - {"clip"}
                if extra:
                    raise ProfileError(f"{key}: unknown field(s) {', '.join(sorted(extra))}")
                if "per_axis" in spec:
                    if not isinstance(spec["per_axis"], (list, tuple)):
                        raise ProfileError(f"{key}: per_axis takes a list of ranges, got {spec['per_axis']!r}")
                    parts = [cls.parse(s, f"{key}[{i}]") for i, s in enumerate(spec["per_axis"])]
                    r = cls("per_axis", min(p.bounds[0] for p in parts) if parts else 0.0,
                            max(p.bounds[1] for p in parts) if parts else 0.0, parts=parts)
                elif "fixed" in spec:
                    r = cls("fixed", float(spec["fixed"]), float(spec["fixed"]))
                elif "choice" in spec:
                    r = cls("choice", choices=list(spec["choice"]))
                elif "normal" in spec:
                    mean, std = spec["normal"]
                    lo, hi = spec.get("clip", [mean - 3 * abs(std), mean + 3 * abs(std)])
                    r = cls("normal", float(lo), float(hi), float(mean), float(std))
                else:
                    d = "uniform" if "uniform" in spec else "loguniform"
                    lo, hi = spec[d]
                    r = cls(d, float(lo), float(hi))
            else:
                raise ProfileError(f"{key}: cannot read {spec!r} as a range; use a number, [min, max], "
                                   "{{loguniform: [min, max]}}, {{normal: [mean, std]}} or {{choice: [...]}}")
        except (TypeError, ValueError) as e:
            if isinstance(e, ProfileError):
                raise
            raise ProfileError(f"{key}: cannot read {spec!r} as a range ({e})") from None
        r.validate(key)
        return r

    def sample(self, rng: np.random.Generator, size: Optional[int | tuple] = None):
        if self.dist == "per_axis":
            if size != len(self.parts):
                raise ProfileError(f"a per_axis range of {len(self.parts)} components drawn as {size!r}")
            # one uniform draw per component, a fixed one's too: the components that are ranges, and every parameter
            # drawn after this one, get the numbers they would get without the fixed ones (the same episodes but
            # for what was fixed), and parts all [lo, hi] draw exactly what [lo, hi] of the vector draws
            return np.array([p.from_unit(u) for p, u in zip(self.parts, rng.random(size))], dtype=float)
        if self.dist == "fixed":
            return np.full(size, self.low) if size is not None else self.low
        if self.dist == "uniform":
            return rng.uniform(self.low, self.high, size)
        if self.dist == "loguniform":
            return np.exp(rng.uniform(math.log(self.low), math.log(self.high), size))
        if self.dist == "normal":
            return np.clip(rng.normal(self.mean, self.std, size), self.low, self.high)
        idx = rng.integers(0, len(self.choices), size)
        return np.asarray(self.choices, dtype=object)[idx] if size is not None else self.choices[int(idx)]

    def from_unit(self, u: float) -> float:
        """The value at ``u`` in [0, 1) of a uniform, loguniform or fixed range (numpy's own arithmetic)."""
        if self.dist == "fixed":
            return self.low
        if self.dist == "uniform":
            return self.low + (self.high - self.low) * u
        lo, hi = math.log(self.low), math.log(self.high)
        return float(np.exp(lo + (hi - lo) * u))

    @property
    def bounds(self) -> tuple[float, float]:
        """The smallest and largest value it can draw (a choice's among its choices)."""
        return (min(self.choices), max(self.choices)) if self.dist == "choice" else (self.low, self.high)

    def to_spec(self):
        if self.dist == "per_axis":
            return {"per_axis": [p.to_spec() for p in self.parts]}
        if self.dist == "fixed":
            return {"fixed": self.low}
        if self.dist == "uniform":
            return [self.low, self.high]
        if self.dist == "loguniform":
            return {"loguniform": [self.low, self.high]}
        if self.dist == "normal":
            return {"normal": [self.mean, self.std], "clip": [self.low, self.high]}
        return {"choice": list(self.choices)}


PER_AXIS = ("uniform", "loguniform", "fixed")
"""the kinds a per_axis component may be: each is drawn from one uniform number"""


def axis_seed(episode_seed: int, axis: str, stream: int = 0) -> np.random.Generator:
    """An RNG owned by one axis of one episode: the same seed gives the same samples whatever else is on."""
    return np.random.default_rng([int(episode_seed) & 0xFFFFFFFF, zlib.crc32(axis.encode()), stream])


class Randomizer:
    """One axis. Subclasses declare ``name`` and ``defaults`` and implement the hooks.

    A default's type says what a parameter is: a range spec (``[lo, hi]``, a distribution mapping) is sampled per
    episode and lands in ``ranges``; a number or a string is a setting and lands in ``settings`` with the
    default's type. A profile that gives a range for a setting, or a number for a range, is refused naming the
    key. ``sample`` draws one episode's parameters for one env from ``rng``; ``apply`` writes them into env
    ``i`` of the simulator. Hooks not needed by an axis stay no-ops.
    """

    name: str = ""
    defaults: dict[str, Any] = {}

    def __init__(self, params: Optional[dict[str, Any]] = None, enabled: bool = True):
        self.enabled = enabled
        self.ranges: dict[str, Range] = {}
        self.settings: dict[str, Any] = {}
        merged = dict(self.defaults)
        for k, v in (params or {}).items():
            if k not in self.defaults:
                raise ProfileError(f"{self.name}.{k}: unknown parameter; known: {', '.join(sorted(self.defaults))}")
            merged[k] = v
        for k, v in merged.items():
            if _is_setting(self.defaults[k]):
                self.settings[k] = _setting(f"{self.name}.{k}", v, self.defaults[k])
            else:
                self.ranges[k] = Range.parse(v, f"{self.name}.{k}")

    # hooks, called by GraspDiceEnv through RandomizerSet
    def on_load_scene(self, env, rng: np.random.Generator) -> None: ...
    def on_load_lighting(self, env) -> None: ...
    def on_scene_built(self, env) -> None: ...
    def on_clear(self, env) -> None:
        """Before the scene is destroyed (reconfiguration, close): let go of what was added to it."""
    def sample(self, rng: np.random.Generator) -> dict[str, Any]:
        return {}
    def apply(self, env, i: int, params: dict[str, Any]) -> None: ...
    def on_step(self, env, i: int, rng: np.random.Generator) -> None: ...
    def on_rgb(self, rgb: np.ndarray, params: dict[str, Any], rng: np.random.Generator) -> np.ndarray:
        return rgb

    def spec(self) -> dict[str, Any]:
        return {**{k: r.to_spec() for k, r in self.ranges.items()}, **self.settings}


def _is_setting(default: Any) -> bool:
    return isinstance(default, (bool, int, float, str))


def _setting(key: str, value: Any, default: Any):
    """A profile's value for a setting, as the default's type."""
    kind = type(default)
    if kind is str:
        if not isinstance(value, str):
            raise ProfileError(f"{key}: expected a string, got {value!r}")
        return value
    if isinstance(value, (list, tuple, dict)) or isinstance(value, str) or (kind is not bool and isinstance(value, bool)):
        raise ProfileError(f"{key}: a single {kind.__name__} (this setting is not sampled), got {value!r}")
    if kind is int and float(value) != int(value):
        raise ProfileError(f"{key}: expected a whole number, got {value!r}")
    return kind(value)


@dataclass
class RandomizerSet:
    """The axes attached to one env. Called by GraspDiceEnv at load, reset, step and on each rendered frame."""

    axes: list[Randomizer] = field(default_factory=list)
    profile_name: str = "none"
    last: list[dict[str, dict]] = field(default_factory=list)
    """per env: axis -> sampled parameters of the current episode"""
    adr: Any = None
    """optional ADR boundary sampler: (axis, param) -> value overrides for this episode"""
    render: dict = field(default_factory=dict)
    """a domain's render settings ({"shader": "rt-fast"}), read by the env when it builds its cameras"""

    def active(self) -> list[Randomizer]:
        return [a for a in self.axes if a.enabled]

    def get(self, name: str) -> Optional[Randomizer]:
        return next((a for a in self.axes if a.name == name), None)

    def _seed(self, env, i: int) -> int:
        return int(env._episode_seed[i]) if env._episode_seed is not None else 0

    def _episode_key(self, env, i: int) -> int:
        """This episode's randomization seed. ManiSkill keeps the episode seed across seedless resets (auto
        resets in a vector env), so episodes after a seeded reset are numbered: (seed, 0), (seed, 1), ... --
        the same seed still gives the same sequence of samples, and no two episodes repeat one."""
        if hasattr(env, "episode_index"):  # the task numbers its episodes (GraspDiceEnv.reset): one count
            seed, count = env.episode_anchor, env.episode_index
        else:
            if not hasattr(self, "_count"):
                self._count = [0] * env.num_envs
            self._count[i] = 0 if getattr(env, "_seeded_reset", True) else self._count[i] + 1
            seed, count = self._seed(env, i), self._count[i]
        if count == 0:
            return seed
        return int(np.random.default_rng([seed & 0xFFFFFFFF, count, 77]).integers(2**31))

    def on_load_scene(self, env) -> None:
        for a in self.active():
            # keyed by the episode's scene (seed block), not by whichever episode happened to reconfigure
            a.on_load_scene(env, axis_seed(env.scene_seed() if hasattr(env, "scene_seed") else self._seed(env, 0),
                                           a.name, stream=7))

    def on_load_lighting(self, env) -> None:
        for a in self.active():
            a.on_load_lighting(env)

    def on_scene_built(self, env) -> None:
        for a in self.active():
            a.on_scene_built(env)

    def on_clear(self, env) -> None:
        for a in self.axes:
            a.on_clear(env)

    def on_episode_start(self, env, env_idx) -> None:
        if not self.last:
            self.last = [dict() for _ in range(env.num_envs)]
        self._step_rng = getattr(self, "_step_rng", [None] * env.num_envs)
        for i in [int(j) for j in env_idx]:
            seed = self._episode_key(env, i)
            sample = {}
            if self.adr is not None:
                boundary = self.adr.begin_episode(axis_seed(seed, "adr"))
                if boundary:
                    sample["adr"] = boundary
            for a in self.active():
                params = a.sample(axis_seed(seed, a.name))
                if self.adr is not None:
                    params = self.adr.override(a.name, params, axis_seed(seed, a.name, stream=3))
                a.apply(env, i, params)
                sample[a.name] = params
            self.last[i] = sample
            self._step_rng[i] = np.random.default_rng([seed & 0xFFFFFFFF, 1])

    def on_step(self, env) -> None:
        for i in range(env.num_envs):
            for a in self.active():
                a.on_step(env, i, self._step_rng[i])

    def on_action(self, env, action):
        for a in self.active():
            if hasattr(a, "on_action"):
                action = a.on_action(env, action, [self.last[i].get(a.name, {}) for i in range(env.num_envs)],
                                     self._step_rng)
        return action

    @contextlib.contextmanager
    def streams_kept(self):
        """Draws made inside (a filmed frame's sensor noise) leave the episodes' step streams as they were, so
        filming an episode does not change it."""
        saved = copy.deepcopy(getattr(self, "_step_rng", None))
        try:
            yield
        finally:
            if saved is not None:
                self._step_rng = saved

    def on_rgb(self, env, rgb: np.ndarray) -> np.ndarray:
        """Image-level sensor model on a rendered uint8 frame batch [N, H, W, 3]."""
        for a in self.active():
            if hasattr(a, "on_rgb") and type(a).on_rgb is not Randomizer.on_rgb:
                for i in range(rgb.shape[0]):
                    rgb[i] = a.on_rgb(rgb[i], self.last[i].get(a.name, {}), self._step_rng[i])
        return rgb

    def info(self, env) -> dict:
        """``info["randomization"]``: per axis, per parameter, a batch [num_envs, ...] of sampled values."""
        out: dict[str, dict] = {}
        if not self.last or not self.last[0]:
            return out
        for axis in self.last[0]:
            if axis == "adr":
                continue
            out[axis] = {}
            for k in self.last[0][axis]:
                vals = [self.last[i][axis][k] for i in range(len(self.last))]
                try:
                    out[axis][k] = np.asarray(vals)
                except (ValueError, TypeError):
                    out[axis][k] = np.asarray(vals, dtype=object)
        return out

    def spec(self) -> dict:
        return {a.name: (a.spec() if a.enabled else "off") for a in self.axes}


def to_jsonable(x: Any) -> Any:
    """Sampled parameters -> plain JSON types (for params.json, demos and checkpoints)."""
    if isinstance(x, dict):
        return {k: to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return to_jsonable(x.tolist())
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    return x
