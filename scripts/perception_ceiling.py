"""How well can a policy that reads one frame do under `full`, if it perceives the dice perfectly? The expert runs
twice on the test seeds: as it is (the dice's true pose), and seeing the dice through the episode's randomized
camera mount as if the mount were the nominal one (where a perfect perceiver of the image, unaware of the mount's
offset, would place it). The second is the ceiling of the expert's strategy for a single-frame vision policy: the
mount's offset does not show in a frame that shows no part of the robot. Two more perceivers split the offset:
one knows the mount's rotation (its translation unknown), one its translation (its rotation unknown): which part
of the offset costs the grasps.

    python scripts/perception_ceiling.py [--episodes 300] [--perceivers NAME ...] [--profile P] [--out results/...json]

``--profile`` (default ``full``, the target's) takes any profile or file, e.g. ``full`` with a narrower mount
(``base: full`` and ``camera: {offset_xyz: [-0.003, 0.003]}``): what the ceiling would be on a better-calibrated arm.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import types
from pathlib import Path

import numpy as np
import sapien
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from s2r.config import SEEDS, EnvConfig  # noqa: E402
from s2r.envs import make_env  # noqa: E402
from s2r.envs.wrappers import TrainObs  # noqa: E402
from s2r.evaluate import FRESH_SCENE, wilson_interval  # noqa: E402
from s2r.io import write_json  # noqa: E402
from s2r.progress import tqdm  # noqa: E402
from s2r.tasks.kinova_gen3 import OPTICAL_TO_SAPIEN  # noqa: E402
from provenance import git_commit  # noqa: E402


class SeenThroughMount:
    """The unwrapped env as the expert reads it, but its dice where the nominal camera model puts what the
    randomized camera sees: p' = T_nominal T_actual^-1 p (one CPU env; the dice's orientation as it is). ``knows``
    "rotation" or "translation": the perceiver's camera model holds that part of the episode's mount offset."""

    def __init__(self, env, knows: str = "nothing"):
        self.__dict__["_env"] = env
        self.__dict__["_knows"] = knows

    def __getattr__(self, name):
        return getattr(self._env, name)

    @property
    def dice(self):
        env = self._env
        link = env.agent.camera_link.pose
        t_link = sapien.Pose(link.p[0].cpu().numpy(), link.q[0].cpu().numpy())
        camera = env.scene.sensors["hand_camera"].camera._render_cameras[0]
        local = camera.get_local_pose()
        offset = local * OPTICAL_TO_SAPIEN.inv()  # the randomizer composes its offset before the nominal mount
        known = dict(rotation=sapien.Pose(q=offset.q), translation=sapien.Pose(p=offset.p)).get(self._knows,
                                                                                                 sapien.Pose())
        actual, nominal = t_link * local, t_link * known * OPTICAL_TO_SAPIEN
        real = env.dice.pose
        p = (nominal * actual.inv() * sapien.Pose(real.p[0].cpu().numpy())).p
        return types.SimpleNamespace(pose=types.SimpleNamespace(p=torch.as_tensor(p, dtype=real.p.dtype)[None],
                                                                q=real.q))


def run(episodes: int, seen: bool, knows: str, profile: str) -> dict:
    # its obs["expert"] is the expert's action, from what it reads
    env = TrainObs(make_env(EnvConfig(profile=profile)))
    if seen:
        env.expert.env = SeenThroughMount(env.unwrapped, knows)
    wins, offsets = 0, []
    desc = ("seen through the mount" + (f", its {knows} known" if knows != "nothing" else "")) if seen else "true pose"
    for k in tqdm(range(episodes), desc=desc, unit="ep"):
        obs, info = env.reset(seed=SEEDS.test.start + k, options=FRESH_SCENE)  # as s2r eval's episodes
        for _ in range(EnvConfig().max_episode_steps):
            if seen:
                offsets.append(float(np.linalg.norm((env.expert.env.dice.pose.p - env.unwrapped.dice.pose.p)[0, :2])))
            obs, _, term, trunc, info = env.step(obs["expert"])
            if term or trunc:
                break
        wins += bool(info.get("success", False))
    env.close()
    out = dict(successes=wins, episodes=episodes, success_rate=wins / episodes, ci95=wilson_interval(wins, episodes))
    if offsets:
        out.update(perceived_offset_mm_median=1000 * float(np.median(offsets)),
                   perceived_offset_mm_p90=1000 * float(np.percentile(offsets, 90)))
    return out


# name -> (sees the dice through the mount, what of the mount's offset its camera model holds)
PERCEIVERS = dict(true_pose=(False, "nothing"), seen_through_mount=(True, "nothing"),
                  seen_rotation_known=(True, "rotation"), seen_translation_known=(True, "translation"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--perceivers", nargs="+", choices=list(PERCEIVERS), default=["true_pose", "seen_through_mount"],
                    help="which experts to run (the split: seen_rotation_known seen_translation_known)")
    ap.add_argument("--profile", default=EnvConfig().profile,
                    help="the randomization the episodes run under (a name or a file)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    res = {k: run(args.episodes, *PERCEIVERS[k], profile=args.profile) for k in args.perceivers}
    for k, r in res.items():
        mm = r.get("perceived_offset_mm_median")
        extra = f", the dice perceived {mm:.1f} mm off (median)" if mm is not None else ""
        print(f"{k}: {r['successes']}/{r['episodes']} = {r['success_rate']:.1%} "
              f"({r['ci95'][0]:.1%} - {r['ci95'][1]:.1%}){extra}")
    if args.out:
        write_json(args.out, dict(command="python scripts/perception_ceiling.py " + " ".join(sys.argv[1:]),
                                  commit=git_commit(), date=time.strftime("%Y-%m-%d"),
                                  machine=f"{os.cpu_count()} CPU cores", profile=args.profile,
                                  seeds=f"{SEEDS.test.start}+",
                                  **res))


if __name__ == "__main__":
    main()
