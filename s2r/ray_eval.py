"""``s2r eval --ray``: the episodes of an evaluation over Ray actors, each hosting one simulator.

An episode is a function of its seed alone (its scene and start included, GraspDiceEnv.scene_key), so the seeds
can be split over any number of actors in any order: each actor evaluates contiguous blocks of seeds with one
in-process simulator, and the driver puts the per-episode outcomes back in seed order -- the same successes and
lengths as a local run on the same seeds (returns to float noise: a batch of one rounds differently).
"""

from __future__ import annotations

import dataclasses


class EvalWorker:
    """One Ray actor: the policy loaded once, one in-process simulator."""

    def __init__(self, cfg, env):
        import torch

        from s2r.envs.vector import make_vector_env
        from s2r.evaluate import _policy_and_env

        torch.set_num_threads(1)
        self.policy = _policy_and_env(cfg)[0]
        self.envs = make_vector_env(env, 1, asynchronous=False)

    def run(self, seed: int, episodes: int) -> dict:
        from s2r.evaluate import evaluate

        return dict(seed=seed, **evaluate(self.policy, self.envs, episodes, seed))


def evaluate_on_ray(cfg, env) -> dict:
    """evaluate()'s result for cfg.episodes seeds from cfg.seed, computed on Ray actors."""
    import ray
    from ray.util import ActorPool

    from s2r.deploy.fleet import connect
    from s2r.progress import tqdm

    connect(cfg.ray, cfg.ray_cpus or None)
    n = max(1, min(cfg.episodes, int(ray.cluster_resources().get("CPU", 1))))
    block = max(1, -(-cfg.episodes // (4 * n)))  # a few blocks per actor: a slow block does not idle the rest
    blocks = [(cfg.seed + s, min(block, cfg.episodes - s)) for s in range(0, cfg.episodes, block)]
    one = dataclasses.replace(cfg, ray=None, video=None)
    actor = ray.remote(num_cpus=1)(EvalWorker)
    pool = ActorPool([actor.remote(one, env) for _ in range(n)])
    out = {}
    bar = tqdm(total=cfg.episodes, desc="eval (ray)", unit="ep")
    for r in pool.map_unordered(lambda a, b: a.run.remote(*b), blocks):
        out[r["seed"]] = r
        bar.update(len(r["successes"]))
    bar.close()
    res = dict(successes=[], returns=[], lengths=[])
    for seed, _ in blocks:
        for k in res:
            res[k] += out[seed][k]
    res["success_rate"] = float(sum(res["successes"]) / len(res["successes"]))
    return res
