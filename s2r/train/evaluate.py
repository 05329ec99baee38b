"""``s2r eval``: success rate, returns and lengths of a checkpoint or of an exported bundle on seeded episodes.

With ``--policy BUNDLE`` the simulator is driven through the path a robot would use: the TorchScript module's
``forward`` (controller units), converted back to the controller's normalized action with the scale that
``policy.json`` publishes.
"""

from __future__ import annotations

import numpy as np
import torch

from s2r.errors import UserError
from s2r.io import write_json
from s2r.train.config import EvalConfig, TrainConfig


def bundle_policy(bundle):
    """A robot-side policy: uint8 image + state -> forward() in controller units -> normalized for the sim."""
    from s2r.train.common import image_input

    scale = torch.tensor(bundle.meta["action"]["scale_from_normalized"], dtype=torch.float32)

    @torch.no_grad()
    def act(o):
        return (bundle.module(image_input(o), o["state"]) / scale).numpy()

    return act


def run(cfg: EvalConfig) -> dict:
    from s2r.deploy import BundleError, load_policy
    from s2r.envs.vector import make_vector_env
    from s2r.train.ppo import agent_policy, env_config, evaluate

    if (cfg.checkpoint is None) == (cfg.policy is None):
        raise UserError("pass exactly one of --checkpoint CKPT or --policy BUNDLE")
    torch.set_num_threads(2)
    if cfg.checkpoint is not None:
        from s2r.export import load_agent
        from s2r.train.common import load_checkpoint

        agent, tcfg = load_agent(load_checkpoint(cfg.checkpoint))
        policy, source = agent_policy(agent), str(cfg.checkpoint)
    else:
        try:
            bundle = load_policy(cfg.policy, with_reference=False)
        except BundleError as e:
            raise UserError(str(e)) from None
        m = bundle.meta
        tcfg = dict(profile=m["randomization_profile"], control_mode=m["controller"],
                    max_episode_steps=m["max_episode_steps"], waypoint_time=m["decision_period_s"],
                    image_size=m["observation"]["image"]["height"], use_depth=m["observation"]["image"]["channels"] == 4,
                    reward_mode=m["training"]["reward_mode"])
        policy, source = bundle_policy(bundle), str(cfg.policy)
    fields = {k: v for k, v in tcfg.items() if k in TrainConfig.__dataclass_fields__ and k != "run_dir"}
    tc = TrainConfig(run_dir="-", **fields)
    if cfg.reward_mode:
        tc.reward_mode = cfg.reward_mode
    envs = make_vector_env(env_config(tc, profile=cfg.profile), cfg.num_envs)
    try:
        res = evaluate(policy, envs, cfg.episodes, cfg.seed, desc="eval")
    finally:
        envs.close()
    out = dict(source=source, profile=cfg.profile or tc.profile, episodes=cfg.episodes, seed=cfg.seed,
               success_rate=res["success_rate"], returns=res["returns"], lengths=res["lengths"],
               successes=res["successes"], mean_return=float(np.mean(res["returns"])))
    write_json(cfg.out, out)
    return dict(out=str(cfg.out), success_rate=out["success_rate"], mean_return=out["mean_return"])
