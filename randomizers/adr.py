"""Automatic domain randomization (OpenAI et al., 2019, "Solving Rubik's Cube with a Robot Hand").

Each tracked parameter has a current range that starts narrow (at its nominal value) and grows towards the
profile's full range. In an episode, with probability ``boundary_prob`` one tracked parameter is pinned to one
end of its current range; the episode's success is reported back for that (parameter, end). When ``buffer``
results have gathered there: mean success >= ``expand_above`` widens that end by ``step`` (a fraction of the
full width), <= ``shrink_below`` narrows it. The trainer owns the ADR that learns; env workers hold copies for
sampling (``state_dict`` travels to them), and the state is saved with checkpoints.
"""

from __future__ import annotations

import copy
from typing import Any, Optional

import numpy as np

from s2r.config import ADRConfig

from .core import ProfileError, RandomizerSet, Range


def _pinned(sampled, v: float):
    """``sampled`` with every number set to ``v``, its shape and types kept: a vector per distractor stays a list of
    lists, an integer (the camera's JPEG quality: OpenCV takes no float) an integer, so the axis applies it as any
    sample of its own."""
    if isinstance(sampled, (list, tuple)):
        return [_pinned(x, v) for x in sampled]
    if isinstance(sampled, bool):
        return sampled
    return int(round(v)) if isinstance(sampled, int) else float(v)


class ADR:
    def __init__(self, randomizers: RandomizerSet, params: Optional[list[str]] = None, cfg: ADRConfig = ADRConfig(),
                 nominal: Optional[dict[str, float]] = None):
        self.cfg = cfg
        self.full: dict[str, tuple[float, float]] = {}
        self.current: dict[str, list[float]] = {}
        self.nominal: dict[str, float] = {}
        self.results: dict[tuple[str, str], list[float]] = {}
        self.randomizers = randomizers
        names = params if params is not None else [
            f"{a.name}.{k}" for a in randomizers.active() for k, r in a.ranges.items()
            if isinstance(r, Range) and r.dist in ("uniform", "loguniform") and r.low < r.high
        ]
        for key in names:
            r = self._range(key)
            if r.dist not in ("uniform", "loguniform") or not r.low < r.high:
                raise ProfileError(f"ADR: {key} is not a numeric [min, max] range")
            lo, hi = r.low, r.high
            mid = (nominal or {}).get(key, (lo + hi) / 2 if r.dist == "uniform" else float(np.sqrt(lo * hi)))
            # each end that share of the way from the nominal value to the full range's end (1: the full range,
            # also where the nominal value is not the middle, as a loguniform range's geometric mean is not)
            w = min(max(cfg.start_width, 0.0), 1.0)
            self.full[key] = (lo, hi)
            self.nominal[key] = mid
            self.current[key] = [w * lo + (1 - w) * mid, w * hi + (1 - w) * mid]  # exact at w = 0 and w = 1
        self.push()
        self._episode: Optional[tuple[str, str]] = None

    def _range(self, key: str) -> Range:
        axis, _, param = key.partition(".")
        a = self.randomizers.get(axis)
        if a is None or param not in a.ranges:
            raise ProfileError(f"ADR: unknown parameter {key!r} (use axis.param, e.g. lighting.ambient)")
        return a.ranges[param]

    def push(self) -> None:
        """Write the current ranges into the randomizers (what ordinary sampling draws from)."""
        for key, (lo, hi) in self.current.items():
            r = self._range(key)
            r.low, r.high = float(lo), float(hi)

    # -- sampling side (in the env) ------------------------------------------------------------------------ #
    def begin_episode(self, rng: np.random.Generator) -> Optional[dict]:
        self._episode = None
        if self.current and rng.random() < self.cfg.boundary_prob:
            keys = sorted(self.current)
            key = keys[int(rng.integers(len(keys)))]
            self._episode = (key, "low" if rng.random() < 0.5 else "high")
        return None if self._episode is None else {"param": self._episode[0], "side": self._episode[1]}

    def override(self, axis: str, params: dict, rng: np.random.Generator) -> dict:
        if self._episode is None:
            return params
        key, side = self._episode
        a, _, p = key.partition(".")
        if a != axis or p not in params:
            return params
        params = dict(params)
        params[p] = _pinned(params[p], self.current[key][0 if side == "low" else 1])
        return params

    # -- learning side (in the trainer) ---------------------------------------------------------------------- #
    def report(self, boundary: Optional[dict], success: float) -> None:
        if not boundary:
            return
        k = (boundary["param"], boundary["side"])
        if k[0] not in self.current:
            return
        buf = self.results.setdefault(k, [])
        buf.append(float(success))
        if len(buf) < self.cfg.buffer:
            return
        mean = float(np.mean(buf))
        buf.clear()
        key, side = k
        lo, hi = self.full[key]
        step = self.cfg.step * (hi - lo)
        cur = self.current[key]
        if mean >= self.cfg.expand_above:
            if side == "low":
                cur[0] = max(lo, cur[0] - step)
            else:
                cur[1] = min(hi, cur[1] + step)
        elif mean <= self.cfg.shrink_below:
            if side == "low":
                cur[0] = min(self.nominal[key], cur[0] + step)
            else:
                cur[1] = max(self.nominal[key], cur[1] - step)
        self.push()

    def progress(self) -> float:
        """Mean fraction of the full ranges reached (0: all at nominal, 1: the whole profile)."""
        fr = [(c[1] - c[0]) / (f[1] - f[0]) for c, f in zip(self.current.values(), self.full.values())]
        return float(np.mean(fr)) if fr else 1.0

    def state_dict(self) -> dict[str, Any]:
        return dict(current=copy.deepcopy(self.current), results={f"{k[0]}|{k[1]}": v for k, v in self.results.items()})

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for key, v in state["current"].items():
            if key in self.current:
                self.current[key] = [float(v[0]), float(v[1])]
        self.results = {tuple(k.split("|")): list(v) for k, v in state.get("results", {}).items()}
        self.push()
