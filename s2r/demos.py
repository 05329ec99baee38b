"""``s2r demos``: scripted-expert episodes in ManiSkill's trajectory format (``.h5`` + ``.json``)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from s2r.config import EnvConfig, EnvFlags, to_dict
from s2r.io import write_json
from s2r.progress import tqdm


@dataclass
class DemosConfig:
    """Record the scripted expert (privileged state) under a randomization profile."""

    out: Path
    """output folder: demos.h5 and demos.json (ManiSkill's RecordEpisode format)"""
    episodes: int = 100
    seed: int = 0
    """episode k is the reset with seed + k"""
    env: EnvFlags = field(default_factory=EnvConfig)
    """the env the demos are recorded in (by default the training recipe's)"""
    name: str = "demos"


def run(cfg: DemosConfig) -> dict:
    from mani_skill.utils.wrappers.record import RecordEpisode

    from s2r.envs import make_env
    from s2r.errors import UserError
    from s2r.randomizers import to_jsonable
    from s2r.tasks import DiceExpert

    if cfg.episodes < 1:
        raise UserError(f"--episodes {cfg.episodes}: need at least one episode")
    env = make_env(cfg.env)
    out = Path(cfg.out)
    env = RecordEpisode(env, str(out), trajectory_name=cfg.name, save_video=False, source_type="scripted",
                        source_desc="s2r DiceExpert (privileged state): approach, descend, close, lift")
    expert = DiceExpert(env)
    successes, randomization = [], []
    bar = tqdm(range(cfg.episodes), desc="demos", unit="ep")
    for k in bar:
        _, info = env.reset(seed=cfg.seed + k)
        randomization.append(to_jsonable({a: {p: v[0] for p, v in d.items()} for a, d in info.get("randomization", {}).items()}))
        for _ in range(cfg.env.max_episode_steps):
            _, _, term, trunc, info = env.step(expert.act())
            if bool(term.any() or trunc.any()):
                break
        successes.append(bool(info["success"].any()))
        bar.set_postfix(success=f"{np.mean(successes):.2f}")
    env.close()
    # Everything sampled for each episode goes beside ManiSkill's own episode record.
    meta_path = out / f"{cfg.name}.json"
    meta = json.loads(meta_path.read_text())
    for ep, r, s in zip(meta["episodes"], randomization, successes):
        ep["randomization"] = r
        ep["expert_success"] = s
    meta["s2r"] = dict(env=to_dict(cfg.env), seed=cfg.seed)
    write_json(meta_path, meta)
    return dict(episodes=cfg.episodes, success_rate=float(np.mean(successes)), h5=str(out / f"{cfg.name}.h5"),
                json=str(meta_path))
