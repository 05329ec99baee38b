"""``s2r export``: a checkpoint -> a self-contained bundle a robot's computer runs with torch alone.

    BUNDLE/policy.pt           TorchScript: forward(image uint8 [B,H,W,C], state [B,S]) -> action [B,A]
                               (controller units), plus normalized(), features(), feature_maps(), value(), sample()
    BUNDLE/policy.json         what the policy expects and emits, generated from s2r.contract (schema s2r.policy/2,
                               docs/policy_json.md)
    BUNDLE/sim_reference.npz   statistics of simulated frames under the training randomization, for the gap
    BUNDLE/policy.onnx         with --format onnx (forward only), checked with onnxruntime when installed
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Tuple

import numpy as np
import torch
import torch.nn as nn

import s2r
from s2r import contract
from s2r.config import SEEDS, EnvConfig, to_dict
from s2r.deploy.bundle import SCHEMA, sha256
from s2r.io import write_bytes, write_json
from s2r.models import ActorCritic, decide, keep_in_workspace


@dataclass
class ExportConfig:
    """Export a training checkpoint as a deployable bundle."""

    checkpoint: Path
    out: Path
    """bundle folder"""
    format: Literal["torchscript", "onnx"] = "torchscript"
    """onnx: also write policy.onnx (TorchScript is always written)"""
    reference_episodes: int = 100
    """simulated episodes (policy acting, training randomization) behind sim_reference.npz"""
    reference_seed: int = SEEDS.reference.start
    """the simulated reference's episodes (s2r.config.SEEDS.reference: no result is reported on them)"""
    num_envs: int = 2
    torch_threads: int = 2


class DeployPolicy(nn.Module):
    """The training modules themselves (preprocess, encoder, actor, critic), with the controller's scaling and the
    workspace limits the simulator enforced in training (``s2r.contract``)."""

    def __init__(self, agent: ActorCritic, scale: np.ndarray, priv_mean: torch.Tensor):
        super().__init__()
        self.preprocess = agent.preprocess
        self.encoder = agent.encoder
        self.actor = agent.actor
        self.heading = agent.heading
        self.critic = agent.critic
        self.asymmetric_critic = agent.asymmetric_critic
        self.register_buffer("log_std", agent.log_std.detach().clone())
        # normalized action -> controller units: position (m), rotation (rad, ManiSkill's sign), gripper as is
        self.register_buffer("scale", torch.as_tensor(scale, dtype=torch.float32).clone())
        self.register_buffer("priv_mean", priv_mean.float().clone())
        self.pos_bound, self.floor_z, self.reach = float(scale[0]), float(contract.FLOOR_Z), float(contract.REACH)
        self.tcp_x = contract.STATE.index("tcp_pose.x")

    @torch.jit.export
    def feature_maps(self, image: torch.Tensor) -> torch.Tensor:
        return self.encoder.feature_maps(self.preprocess(image))

    @torch.jit.export
    def features(self, image: torch.Tensor) -> torch.Tensor:
        """The encoder embedding the gap metrics compare (the pooled feature_maps)."""
        return self.encoder.pool(self.feature_maps(image))

    @torch.jit.export
    def head(self, maps: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """Normalized mean action from feature maps (lets a tool take gradients at the maps: CAMs)."""
        return self.heading.rotate(self.actor(torch.cat([self.encoder.pool(maps), state], dim=1)), state)

    @torch.jit.export
    def normalized(self, image: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """Deterministic action in [-1, 1] per dimension (what the simulator's controller takes), inside the
        workspace (floor, reach) from the state's tcp position; the gripper is +1 (open) or -1 (close)."""
        return self._normalized_from_maps(self.feature_maps(image), state)

    def _normalized_from_maps(self, maps: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        a = decide(self.head(maps, state))
        return keep_in_workspace(a, state[:, self.tcp_x:self.tcp_x + 3], self.pos_bound, self.floor_z, self.reach)

    @torch.jit.export
    def features_and_action(self, image: torch.Tensor, state: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
        """features() and forward() from one pass of the encoder (what replay needs per frame)."""
        maps = self.feature_maps(image)
        return self.encoder.pool(maps), self.to_controller(self._normalized_from_maps(maps, state))

    def to_controller(self, a: torch.Tensor) -> torch.Tensor:
        rot = a[:, 3:6]
        n = torch.linalg.vector_norm(rot, dim=1, keepdim=True).clamp(min=1.0)  # the controller clips it by norm
        return torch.cat([a[:, :3], rot / n, a[:, 6:]], dim=1) * self.scale

    def forward(self, image: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """Deterministic action in controller units: [dx, dy, dz (m), drx, dry, drz (rad), gripper (-1..1)]."""
        return self.to_controller(self.normalized(image, state))

    @torch.jit.export
    def sample(self, image: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        mean = self.head(self.feature_maps(image), state)
        a = (mean + torch.randn_like(mean) * self.log_std.exp()).clamp(-1.0, 1.0)
        return self.to_controller(keep_in_workspace(a, state[:, self.tcp_x:self.tcp_x + 3], self.pos_bound,
                                                    self.floor_z, self.reach))

    @torch.jit.export
    def value_from_maps(self, maps: torch.Tensor, state: torch.Tensor, priv: torch.Tensor) -> torch.Tensor:
        feat = self.encoder.pool(maps)
        if self.asymmetric_critic:
            return self.critic(torch.cat([feat, state, priv], dim=1)).squeeze(-1)
        return self.critic(torch.cat([feat, state], dim=1)).squeeze(-1)

    @torch.jit.export
    def value(self, image: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """The critic's value; privileged inputs (unknown on a robot) are set to their simulated mean."""
        priv = self.priv_mean.unsqueeze(0).expand(image.shape[0], -1)
        return self.value_from_maps(self.feature_maps(image), state, priv)


def policy_meta(env: EnvConfig, ckpt: dict, env_info: dict) -> dict:
    """policy.json: the contract's layouts, scaling, gripper mapping and workspace, with this policy's settings."""
    size = env.image_size
    fovy = env_info["fovy"]
    focal = size / 2 / np.tan(fovy / 2)
    channels = 4 if env.use_depth else 3
    period = 1.0 / env_info["control_freq"]
    return {
        "schema": SCHEMA,
        "s2r_version": s2r.__version__,
        "task": env.env_id,
        "robot": "kinova_gen3",
        "controller": env.control_mode,
        "control_freq_hz": env_info["control_freq"],
        "decision_period_s": period,
        "max_episode_steps": env.max_episode_steps,
        "env": to_dict(env),
        "observation": {
            "image": {
                "camera": contract.CAMERA,
                "frame": f"{contract.CAMERA_FRAME} (Kinova vision module colour sensor; optical: x right, y down, "
                         "z forward)",
                "height": size, "width": size, "channels": channels, "dtype": "uint8",
                "color_order": "RGB" + ("D" if channels == 4 else ""),
                "fov_y_rad": fovy, "fov_x_rad": fovy,
                "intrinsics": {"fx": focal, "fy": focal, "cx": size / 2, "cy": size / 2},
                "crop": "centre crop to this field of view and a square aspect, then resize (s2r.deploy.adapt)",
                "depth_units": "mm (uint16 as 4th channel)" if channels == 4 else None,
            },
            "state": {**contract.STATE.as_json(), "joint_aliases": contract.JOINT_ALIASES,
                      "frame": "tcp_pose in the robot base frame, quaternion wxyz"},
        },
        "action": contract.action_json(env.control_mode, period),
        "workspace": contract.workspace_json(),
        "randomization_profile": env.profile,
        "object": object_json(env),
        "camera_mount": camera_mount_json(env),
        "training": {"global_step": ckpt["global_step"], "update": ckpt["update"],
                     "eval_success_rate": ckpt.get("eval_success_rate"), "best_eval_success_rate": ckpt.get("best"),
                     "reward_mode": env.reward_mode, "seed": ckpt["config"].get("seed")},
        "methods": {"forward": "action (controller units), inside the workspace",
                    "normalized": "action in [-1, 1], inside the workspace",
                    "features": "encoder embedding [B, F]", "feature_maps": "[B, F, h, w]",
                    "value": "critic value (privileged inputs at their sim mean)", "sample": "stochastic action"},
        "files": {"policy.pt": "TorchScript", "sim_reference.npz": "simulated-frame statistics for s2r replay"},
    }


def object_json(env: EnvConfig) -> dict:
    """The dice edges the policy was trained on: its profile's ``object.dice_size``, or the task's default edge where
    the object axis is off. A replay compares the edge a log's gripper closed on with them."""
    from s2r.randomizers.profiles import load_profile

    axis = load_profile(env.profile, env.axes).get("object")
    if not axis.enabled:
        return {"dice_edge_m": [contract.DICE_EDGE_M] * 2, "source": "the task's default dice (object axis off)"}
    lo, hi = axis.ranges["dice_size"].bounds
    return {"dice_edge_m": [float(lo), float(hi)], "source": f"profile {env.profile}: object.dice_size"}


def camera_mount_json(env: EnvConfig) -> dict:
    """The wrist camera's mount offsets the policy was trained on, per component ([lo, hi] each): its profile's
    ``camera.offset_xyz`` (across the view x, y, along it; metres) and ``offset_rpy`` (turned about the optical x, y,
    z axes; radians), or the calibrated mount where the camera axis is off. A replay compares the mount a depth log
    reads with them (s2r.deploy.mount.outside_training)."""
    from s2r.randomizers.profiles import load_profile

    axis = load_profile(env.profile, env.axes).get("camera")
    if not axis.enabled:
        return {"offset_xyz_m": [[0.0, 0.0]] * 3, "offset_rpy_rad": [[0.0, 0.0]] * 3,
                "source": "the calibrated mount (camera axis off)"}

    def parts(key: str) -> list:
        r = axis.ranges[key]
        return [list(map(float, p.bounds)) for p in (r.parts if r.dist == "per_axis" else [r] * 3)]

    return {"offset_xyz_m": parts("offset_xyz"), "offset_rpy_rad": parts("offset_rpy"),
            "source": f"profile {env.profile}: camera.offset_xyz / offset_rpy"}


def sim_reference(agent: ActorCritic, env: EnvConfig, episodes: int, seed: int, num_envs: int):
    """Run the policy in the simulator under its training randomization; keep what the gap needs."""
    from s2r.envs.vector import make_vector_env, to_torch
    from s2r.gap import ColorStats
    from s2r.models import image_input

    envs = make_vector_env(env, num_envs)
    feats, actions, frames, privs, states = [], [], [], [], []
    color = ColorStats()
    done_eps = 0
    obs, _ = envs.reset(seed=[seed + i for i in range(num_envs)])
    with torch.no_grad():
        while done_eps < episodes:
            o = to_torch(obs)
            img = image_input(o)
            feat = agent.features(img)
            feats.append(feat.numpy())
            a = decide(agent.actor_mean(feat, o["state"]))  # agent(img, state), the encoder run once
            actions.append(a.numpy())
            privs.append(o["priv"].numpy())
            states.append(o["state"].numpy())
            if len(frames) < 64:
                frames.extend(list(obs["rgb"]))
            color.update(obs["rgb"])
            obs, _, term, trunc, info = envs.step(a.numpy())
            done_eps += int((term | trunc).sum())
    info = envs.call("env_info")[0]
    envs.close()
    F, A = np.concatenate(feats), np.concatenate(actions)
    ref = dict(
        feature_mean=F.mean(0), feature_cov=np.cov(F, rowvar=False), feature_sample=F[:1024],
        color_hist=color.hist, color_mean=color.mean, color_std=color.std,
        action_mean=A.mean(0), action_std=A.std(0), action_sample=A[:1024],
        frames=np.stack(frames[:64]).astype(np.uint8), priv_mean=np.concatenate(privs).mean(0),
        state_mean=np.concatenate(states).mean(0), n_frames=np.array(len(F)),
    )
    return ref, info


def run(cfg: ExportConfig) -> dict:
    from s2r.checkpoint import load_agent, load_checkpoint
    from s2r.errors import UserError

    torch.set_num_threads(cfg.torch_threads)
    ckpt = load_checkpoint(cfg.checkpoint)
    agent, env = load_agent(ckpt)
    out = Path(cfg.out)
    if cfg.reference_episodes < 1:
        raise UserError(f"--reference-episodes {cfg.reference_episodes}: need at least one")
    ref, env_info = sim_reference(agent, env, cfg.reference_episodes, cfg.reference_seed, cfg.num_envs)
    eager = DeployPolicy(agent, contract.action_scale(env.control_mode), torch.as_tensor(ref["priv_mean"])).eval()
    module = torch.jit.script(eager)
    buf = io.BytesIO()
    torch.jit.save(module, buf)
    write_bytes(out / "policy.pt", buf.getvalue())
    npz = io.BytesIO()
    np.savez_compressed(npz, **ref)
    write_bytes(out / "sim_reference.npz", npz.getvalue())
    meta = policy_meta(env, ckpt, env_info)
    meta["policy_sha256"] = sha256(out / "policy.pt")
    if cfg.format == "onnx":
        meta["files"]["policy.onnx"] = export_onnx(eager, module, out / "policy.onnx", meta)
    write_json(out / "policy.json", meta)
    size = sum(f.stat().st_size for f in out.iterdir() if f.is_file())
    return dict(bundle=str(out), policy_pt_bytes=(out / "policy.pt").stat().st_size, bundle_bytes=size,
                sim_frames=int(ref["n_frames"]), sha256=meta["policy_sha256"])


def export_onnx(eager: nn.Module, module: torch.jit.ScriptModule, path: Path, meta: dict) -> str:
    """forward() as ONNX; checked against TorchScript with onnxruntime when it is installed."""
    h, w, c = (meta["observation"]["image"][k] for k in ("height", "width", "channels"))
    img = torch.randint(0, 255, (2, h, w, c), dtype=torch.uint8)
    st = torch.randn(2, meta["observation"]["state"]["dim"])

    class Fwd(nn.Module):
        def __init__(self, m):
            super().__init__()
            self.m = m

        def forward(self, image, state):
            return self.m(image, state)

    buf = io.BytesIO()
    torch.onnx.export(Fwd(eager), (img, st), buf, input_names=["image", "state"], output_names=["action"],
                      dynamic_axes={"image": {0: "batch"}, "state": {0: "batch"}, "action": {0: "batch"}},
                      opset_version=17, dynamo=False)
    write_bytes(path, buf.getvalue())
    try:
        import onnxruntime as ort
    except ImportError:
        return "ONNX (forward only; onnxruntime not installed, not checked)"
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = sess.run(None, {"image": img.numpy(), "state": st.numpy()})[0]
    want = module(img, st).detach().numpy()
    err = float(np.abs(got - want).max())
    if err > 1e-4:
        raise RuntimeError(f"ONNX export disagrees with TorchScript by {err}")
    return f"ONNX (forward only; onnxruntime agrees to {err:.1e})"
