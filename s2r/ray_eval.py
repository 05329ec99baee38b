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
    """evaluate()'s result for cfg.episodes seeds from cfg.seed, computed on Ray actors. Under a path-traced shader
    an actor is replaced by a fresh one after ``RT_EPISODES_PER_WORKER`` episodes (``cfg.episodes_per_worker``
    for any other), as the local workers are: lavapipe slows 10-20x after ~145 path-traced episodes a process."""
    import ray

    from s2r.deploy.fleet import connect
    from s2r.evaluate import episodes_per_worker, merge_runs
    from s2r.progress import tqdm

    connect(cfg.ray, cfg.ray_cpus or None)
    n = max(1, min(cfg.episodes, int(ray.cluster_resources().get("CPU", 1))))
    per = episodes_per_worker(cfg, env)
    block = max(1, min(per, -(-cfg.episodes // (4 * n))))  # a few blocks per actor: a slow one does not idle the rest
    blocks = [(cfg.seed + s, min(block, cfg.episodes - s)) for s in range(0, cfg.episodes, block)]
    actor = ray.remote(num_cpus=1)(EvalWorker)
    one = dataclasses.replace(cfg, ray=None, video=None)
    bar = tqdm(total=cfg.episodes, desc="eval (ray)", unit="ep")
    out, started = _run_blocks(lambda: actor.remote(one, env), blocks, n, per, bar)
    bar.close()
    return dict(merge_runs([out[seed] for seed, _ in blocks]), actors_started=started)


def _run_blocks(new_actor, blocks: list, n: int, per: int, bar) -> tuple[dict, int]:
    """Seed blocks over n actors, the next block to whichever finishes first; an actor that would pass ``per``
    episodes is killed and a fresh one takes its place. Returns {first seed: result} and the actors started."""
    import ray

    todo, running, started = list(blocks), {}, 0

    def give(slot: list) -> None:
        seed, k = todo.pop(0)
        slot[1] += k
        running[slot[0].run.remote(seed, k)] = slot

    for _ in range(min(n, len(todo))):
        started += 1
        give([new_actor(), 0])
    out = {}
    while running:
        [done], _ = ray.wait(list(running), num_returns=1)
        slot = running.pop(done)
        r = ray.get(done)
        out[r["seed"]] = r
        bar.update(len(r["successes"]))
        if todo and slot[1] + todo[0][1] > per:
            ray.kill(slot[0])
            slot[0], slot[1] = new_actor(), 0
            started += 1
        if todo:
            give(slot)
        else:
            ray.kill(slot[0])
    return out, started
