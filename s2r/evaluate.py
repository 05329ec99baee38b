"""``s2r eval``: success rate, returns and lengths of a checkpoint or of an exported bundle on seeded episodes.

With ``--policy BUNDLE`` the simulator is driven through the path a robot would use: the TorchScript module's
``forward`` (controller units), converted back to the controller's normalized action with the scale that
``policy.json`` publishes. The trainer's held-out evaluations call ``evaluate`` too.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from s2r.config import SEEDS
from s2r.progress import tqdm


@dataclass
class EvalConfig:
    """Evaluate a checkpoint, or an exported bundle through the path a robot would use."""

    out: Path
    """report JSON: success_rate, per-episode returns and lengths"""
    checkpoint: Optional[Path] = None
    policy: Optional[Path] = None
    """an exported bundle folder (policy.pt + policy.json)"""
    episodes: int = 100
    seed: int = SEEDS.test.start
    """episode k runs on seed + k; the default is the test range (s2r.config.SEEDS), apart from training's and from
    the seeds the trainer picks best.pt on"""
    profile: Optional[str] = None
    """default: the profile the policy was trained with"""
    num_envs: int = 2
    reward_mode: Optional[str] = None
    image_shift: tuple[int, int] = (0, 0)
    """move every frame the policy sees right by DU and down by DV pixels as a whole (edge pixels repeated), as a
    camera off its calibration moves it. `s2r replay` reads such an offset from a log (gap.reaim.shift_px, the move
    that makes the log look calibrated to the policy): pass minus it to emulate that camera here"""
    camera_mount: Optional[tuple[float, float, float]] = None
    """TILT_X TILT_Y ALONG_M: mount the wrist camera as `s2r replay` read it from a depth log (camera_mount:
    tilt_rad, along_view_m), the rest of the world as --profile draws it (randomizers.profiles.with_mount): the
    closed loop a matched camera gives this policy"""
    camera_across: Optional[tuple[float, float]] = None
    """DX DY (m): with --camera-mount, the camera's move across its view as the replay read it from the log's grasps
    (camera_mount.across_view_m); without it that move is drawn as --profile draws it"""
    camera_mount_se: Optional[tuple[float, ...]] = None
    """SE_TILT_X SE_TILT_Y SE_ALONG [SE_DX SE_DY]: the reading's standard errors (camera_mount.uncertainty.se): each
    read number drawn per episode within +-sqrt(3) SE of it, the success then the mean over what the mount may be
    (a reading near a steep edge of the policy's tolerance predicts badly as one point); without it, fixed"""
    torch_threads: int = 2
    """threads of the policy's inference in this process"""
    video: Optional[Path] = None
    """write an mp4 per episode here: the wrist camera beside a third-person view, decision, action, outcome"""
    video_episodes: int = 10
    """film the first this many episodes (0: every one)"""
    video_fps: float = 10.0
    """frames per simulated second, rendered inside each waypoint (not one frame per decision)"""
    ray: Optional[str] = None
    """run the episodes on Ray actors, one simulator each (s2r/ray_eval.py): `local`, `auto` or HOST:PORT; the
    same per-episode outcomes as a local run (needs `pip install 's2r[ray]'`)"""
    ray_cpus: int = 0
    """CPUs of a local Ray cluster (0: all)"""
    episodes_per_worker: Optional[int] = None
    """fresh workers (or Ray actors) after this many episodes each (default: RT_EPISODES_PER_WORKER under a
    path-traced shader, else never); the outcomes do not change, as episode k's scene and actions are functions
    of its seed alone"""


RT_EPISODES_PER_WORKER = 100
"""on lavapipe, after ~145 path-traced episodes in one process every frame gets 10-20x slower (LLVM compiling in
each render; the same seeds in a fresh process run at the usual speed: docs/domains.md, 2026-12-18)"""


def agent_policy(agent):
    """The deterministic action of an eager ActorCritic, for evaluate()."""
    import torch

    from s2r.models import image_input

    @torch.no_grad()
    def act(o) -> np.ndarray:
        return agent(image_input(o), o["state"]).numpy()
    return act


def bundle_policy(bundle):
    """A robot-side policy: uint8 image + state -> forward() in controller units -> normalized for the sim."""
    import torch

    from s2r.models import image_input

    scale = torch.tensor(bundle.meta["action"]["scale_from_normalized"], dtype=torch.float32)

    @torch.no_grad()
    def act(o):
        return (bundle.module(image_input(o), o["state"]) / scale).numpy()
    return act


def moved_policy(policy, du: int, dv: int):
    """``policy`` on observations whose camera channels are moved right by ``du`` and down by ``dv`` pixels, the
    move of s2r.gap.reaim.shifted (--image-shift)."""
    import torch

    from s2r.gap.reaim import shifted

    def act(o):
        o = dict(o)
        for key in ("rgb", "depth"):
            if key in o:
                o[key] = torch.from_numpy(shifted(o[key].numpy(), du, dv))
        return policy(o)
    return act


FRESH_SCENE = dict(reconfigure=True)
"""reset options for an evaluated episode: a scene built for it, as `s2r eval` of that seed alone builds one. The
physics engine keeps contact state across a worker's episodes that no reset clears (returns moved by 1e-7, one
grasp in ten flipped); ~0.16 s an episode"""


def evaluate(policy, envs, episodes: int, seed: int, desc: str | None = None, on_step=None, on_reel=None) -> dict:
    """Episode k on seed ``seed + k``, deterministic actions: rounds of one episode per worker. ``on_step(obs,
    reward, term, trunc, info, running)``, if given, sees every step (the trainer's critic probe); ``on_reel(k,
    reel)`` gets each episode's frames when the workers film (``envs.call("film", fps)``)."""
    from s2r.envs.vector import final_infos, to_torch

    n = envs.num_envs
    successes, returns, lengths = [], [], []
    bar = tqdm(total=episodes, desc=desc, unit="ep", disable=None if desc else True)
    for first in range(0, episodes, n):
        k = min(n, episodes - first)
        obs, _ = envs.reset(seed=[seed + first + i for i in range(n)], options=FRESH_SCENE)
        ret, length, running = np.zeros(n), np.zeros(n, int), np.arange(n) < k
        ok = np.zeros(n, bool)
        while running.any():
            o = to_torch(obs)
            obs, r, term, trunc, info = envs.step(one_by_one(policy, o, n))
            if on_step is not None:
                on_step(o, r, term, trunc, info, running.copy())
            ret += r * running
            length += running
            done = term | trunc
            for i, fi in zip(np.flatnonzero(done), final_infos(info, done)):
                if running[i]:
                    ok[i], running[i] = bool(fi.get("success", False)), False
        if on_reel is not None:
            for i, reels in enumerate(envs.call("take_film")[:k]):
                if reels:
                    on_reel(first + i, reels[0])
        successes += ok[:k].tolist()
        returns += ret[:k].tolist()
        lengths += length[:k].tolist()
        bar.update(k)
        bar.set_postfix(success=f"{np.mean(successes):.2f}")
    bar.close()
    return dict(success_rate=float(np.mean(successes)), returns=returns, lengths=lengths, successes=successes)


def _policy_and_env(cfg: EvalConfig):
    from s2r.checkpoint import load_agent, load_checkpoint
    from s2r.config import EnvConfig
    from s2r.deploy import BundleError, load_policy
    from s2r.errors import UserError

    if cfg.checkpoint is not None:
        agent, env = load_agent(load_checkpoint(cfg.checkpoint))
        policy, source = agent_policy(agent), str(cfg.checkpoint)
    else:
        try:
            bundle = load_policy(cfg.policy, with_reference=False)
        except BundleError as e:
            raise UserError(str(e)) from None
        policy, env, source = bundle_policy(bundle), EnvConfig(**bundle.meta["env"]), str(cfg.policy)
    if tuple(cfg.image_shift) != (0, 0):
        policy = moved_policy(policy, *cfg.image_shift)
    return policy, env, source


def run(cfg: EvalConfig) -> dict:
    import torch

    from s2r.errors import UserError
    from s2r.io import write_json

    if (cfg.checkpoint is None) == (cfg.policy is None):
        raise UserError("pass exactly one of --checkpoint CKPT or --policy BUNDLE")
    if cfg.ray:
        from s2r.deploy.fleet import check_ray

        check_ray()
        if cfg.video is not None:
            raise UserError("--video films in this process; drop --ray or --video")
    if cfg.episodes < 1 or cfg.num_envs < 1:
        raise UserError(f"--episodes {cfg.episodes} / --num-envs {cfg.num_envs}: need at least one of each")
    torch.set_num_threads(cfg.torch_threads)
    policy, env, source = _policy_and_env(cfg)
    env.profile = cfg.profile or env.profile
    env.reward_mode = cfg.reward_mode or env.reward_mode
    _check_profile(env, "--profile" if cfg.profile else f"{source}'s profile (pass --profile)")
    if (cfg.camera_across is not None or cfg.camera_mount_se is not None) and cfg.camera_mount is None:
        raise UserError("--camera-across and --camera-mount-se go with --camera-mount TILT_X TILT_Y ALONG_M (the "
                        "replay reads them all)")
    if cfg.camera_mount_se is not None and len(cfg.camera_mount_se) not in (3, 5):
        raise UserError(f"--camera-mount-se: 3 numbers (tilt x, tilt y, along) or 5 (and across x, y), got "
                        f"{len(cfg.camera_mount_se)}")
    if cfg.camera_mount is not None:
        from s2r.randomizers.profiles import with_mount

        tx, ty, along = cfg.camera_mount
        env.profile = with_mount(env.profile, (tx, ty), along, cfg.camera_across, cfg.camera_mount_se)
        _check_profile(env, "--camera-mount")
    if cfg.ray:
        from s2r.ray_eval import evaluate_on_ray

        res = evaluate_on_ray(cfg, env)
    else:
        res = _local_rollouts(cfg, policy, env)
    out = report(res, source=source, profile=env.profile, seed=cfg.seed)
    if tuple(cfg.image_shift) != (0, 0):
        out["image_shift"] = [int(x) for x in cfg.image_shift]
    if cfg.camera_mount is not None:
        out["camera_mount"] = [float(x) for x in cfg.camera_mount]
        if cfg.camera_across is not None:
            out["camera_across"] = [float(x) for x in cfg.camera_across]
        if cfg.camera_mount_se is not None:
            out["camera_mount_se"] = [float(x) for x in cfg.camera_mount_se]
    lo, hi = out["success_ci95"]
    write_json(cfg.out, out)
    print(f"success {sum(res['successes'])}/{cfg.episodes} = {res['success_rate']:.1%} "
          f"(95% interval {lo:.1%} - {hi:.1%}) on seeds {cfg.seed} - {cfg.seed + cfg.episodes - 1}")
    return dict(out=str(cfg.out), success_rate=out["success_rate"], success_ci95=[lo, hi],
                mean_return=out["mean_return"])


def _check_profile(env, where: str) -> None:
    """A bad --profile (or domain file, or a bundle's profile file since moved) as one line before any worker
    starts, as every other command does."""
    from s2r.errors import UserError
    from s2r.randomizers import ProfileError, load_profile

    try:
        load_profile(env.profile, axes=env.axes)
    except ProfileError as e:
        raise UserError(f"{where}: {e}") from None


def _local_rollouts(cfg: EvalConfig, policy, env) -> dict:
    """The episodes on local workers, in runs of ``episodes_per_worker`` each on fresh ones (filmed in the first)."""
    from s2r.envs.vector import make_vector_env

    step = max(1, episodes_per_worker(cfg, env)) * cfg.num_envs
    parts = []
    for first in range(0, cfg.episodes, step):
        envs = make_vector_env(env, cfg.num_envs)
        try:
            film = _Filming(cfg, envs, env) if cfg.video is not None and first == 0 else None
            parts.append(evaluate(policy, envs, min(step, cfg.episodes - first), cfg.seed + first, desc="eval",
                                  on_reel=film))
            if film is not None:
                film.close()
        finally:
            envs.close()
    return merge_runs(parts)


def merge_runs(parts: list[dict]) -> dict:
    """Runs on consecutive seed ranges, in order, as one (episode k is seed + k whatever the run)."""
    merged = {k: sum((p[k] for p in parts), []) for k in ("returns", "lengths", "successes")}
    return dict(merged, success_rate=float(np.mean(merged["successes"])))


def report(res: dict, source: str, profile, seed: int) -> dict:
    """The evaluation's JSON: the episodes' outcomes with their rate's Wilson interval and the mean return."""
    return dict(source=source, profile=profile, episodes=len(res["successes"]), seed=seed,
                success_rate=res["success_rate"], success_ci95=list(wilson_interval(sum(res["successes"]),
                                                                                   len(res["successes"]))),
                returns=res["returns"], lengths=res["lengths"], successes=res["successes"],
                mean_return=float(np.mean(res["returns"])))


def episodes_per_worker(cfg: EvalConfig, env) -> int:
    """How many episodes a worker (or Ray actor) runs before a fresh one takes over (RT_EPISODES_PER_WORKER)."""
    from s2r.randomizers.profiles import resolve

    traced = env.profile is not None and str(resolve(env.profile)[2].get("shader", "")).startswith("rt")
    return cfg.episodes_per_worker or (RT_EPISODES_PER_WORKER if traced else cfg.episodes)


class _Filming:
    """evaluate()'s on_reel for --video: each filmed episode's mp4, composed and encoded in a thread while the
    workers simulate the next round; close() waits for the last ones (and raises an encoder's error)."""

    def __init__(self, cfg: EvalConfig, envs, env):
        from concurrent.futures import ThreadPoolExecutor

        self.cfg, self.envs, self.decisions = cfg, envs, env.max_episode_steps
        self.last = cfg.seed + (cfg.video_episodes or cfg.episodes) - 1
        self.pool, self.pending = ThreadPoolExecutor(max_workers=1, thread_name_prefix="video"), []
        envs.call("film", cfg.video_fps)

    def __call__(self, k: int, reel: dict) -> None:
        seed = self.cfg.seed + k
        if seed <= self.last:
            self.pending.append(self.pool.submit(self._write, seed, reel))
        if seed >= self.last:  # the rest of the evaluation runs at full speed
            self.envs.call("film", 0)

    def _write(self, seed: int, reel: dict) -> None:
        from s2r.video import reel_frames, write_mp4

        write_mp4(Path(self.cfg.video) / f"episode_{seed}.mp4", reel_frames(reel, seed, self.decisions),
                  self.cfg.video_fps)

    def close(self) -> None:
        self.pool.shutdown(wait=True)
        for f in self.pending:
            f.result()


def one_by_one(policy, o: dict, n: int) -> np.ndarray:
    """The policy on each worker's observation alone: a batch of 2 rounds differently from a batch of 1 (~6e-7
    on a trained policy's actions), which contact amplifies into another outcome now and then, so an episode's
    actions must not depend on which episodes share its batch (seed k alone = seed k among 300, any worker count)."""
    if n == 1:
        return policy(o)
    return np.concatenate([policy({k: v[i:i + 1] for k, v in o.items()}) for i in range(n)])


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a success rate (95% by default): unlike the normal approximation it stays in
    [0, 1] and is not empty at 0/n or n/n."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))
