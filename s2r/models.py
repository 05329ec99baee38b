"""The policy's networks, in torch alone (no simulator): exported to TorchScript as they are.

``Preprocess`` is the one image preprocessing of s2r: training calls it, ``policy.pt`` contains it, and the MCAP
adapter feeds it. uint8 ``[B, H, W, C]`` in, normalized float ``[B, C, h, w]`` at the policy's resolution out.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Optional

import torch
import torch.nn as nn
import torch.nn.functional as F

from s2r import contract

# Per-channel statistics of GraspDice wrist frames under the `full` profile (rounded), RGB then depth (m).
RGB_MEAN = (0.45, 0.42, 0.40)
RGB_STD = (0.25, 0.25, 0.25)


class Preprocess(nn.Module):
    """uint8 [B, H, W, C] (RGB, optionally + depth in mm as a 4th channel) -> float [B, C, size, size]."""

    def __init__(self, size: int = 64, channels: int = 3, depth_scale_m: float = 1.0):
        super().__init__()
        self.size = size
        self.channels = channels
        mean = list(RGB_MEAN) + [0.3] * (channels - 3)
        std = list(RGB_STD) + [0.2] * (channels - 3)
        self.register_buffer("mean", torch.tensor(mean).view(1, channels, 1, 1))
        self.register_buffer("std", torch.tensor(std).view(1, channels, 1, 1))
        self.depth_scale_m = depth_scale_m

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        x = image.permute(0, 3, 1, 2).float()
        rgb = x[:, :3] / 255.0
        if self.channels > 3:
            x = torch.cat([rgb, x[:, 3:] * (self.depth_scale_m / 1000.0)], dim=1)
        else:
            x = rgb
        if x.shape[-2] != self.size or x.shape[-1] != self.size:
            x = F.interpolate(x, size=(self.size, self.size), mode="bilinear", align_corners=False, antialias=True)
        return (x - self.mean) / self.std


class ResBlock(nn.Module):
    def __init__(self, c: int):
        super().__init__()
        self.conv1 = nn.Conv2d(c, c, 3, padding=1)
        self.conv2 = nn.Conv2d(c, c, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.conv2(F.relu(self.conv1(F.relu(x))))


class Encoder(nn.Module):
    """A small ResNet ending in global average pooling (the seed's backbone shape).

    A grasp needs to know *where* the dice is, which plain average pooling throws away. Two things keep it:
    coordinate channels on the input (CoordConv), and, beside the average of each last map, where that map's
    mass lies: ``pool="keypoints"`` (default) a spatial soft-argmax per channel (x, y of softmax(map); Levine et
    al.'s deep spatial autoencoders), ``"moments"`` the averages of map*x and map*y, ``"avg"`` nothing more.
    """

    def __init__(self, in_channels: int = 3, widths: tuple[int, ...] = (16, 32, 64), pool: str = "keypoints"):
        super().__init__()
        if pool not in ("keypoints", "moments", "avg"):
            raise ValueError(f"Encoder pool {pool!r}: use keypoints, moments or avg")
        layers: list[nn.Module] = [nn.Conv2d(in_channels + 2, widths[0], 3, stride=2, padding=1)]
        c = widths[0]
        for w in widths[1:]:
            layers += [nn.Conv2d(c, w, 3, stride=2, padding=1), ResBlock(w)]
            c = w
        self.body = nn.Sequential(*layers)
        self.pool_mode = pool
        self.out_dim = c * (1 if pool == "avg" else 3)

    def feature_maps(self, x: torch.Tensor) -> torch.Tensor:
        b, _, h, w = x.shape
        ys = torch.linspace(-1.0, 1.0, h, device=x.device, dtype=x.dtype).view(1, 1, h, 1).expand(b, 1, h, w)
        xs = torch.linspace(-1.0, 1.0, w, device=x.device, dtype=x.dtype).view(1, 1, 1, w).expand(b, 1, h, w)
        return F.relu(self.body(torch.cat([x, ys, xs], dim=1)))

    def pool(self, maps: torch.Tensor) -> torch.Tensor:
        """Global average pooling of the maps, and where each map's mass lies (see the class)."""
        avg = maps.mean(dim=(2, 3))
        if self.pool_mode == "avg":
            return avg
        b, c, h, w = maps.shape
        ys = torch.linspace(-1.0, 1.0, h, device=maps.device, dtype=maps.dtype).view(1, 1, h, 1)
        xs = torch.linspace(-1.0, 1.0, w, device=maps.device, dtype=maps.dtype).view(1, 1, 1, w)
        if self.pool_mode == "moments":
            return torch.cat([avg, (maps * xs).mean(dim=(2, 3)), (maps * ys).mean(dim=(2, 3))], dim=1)
        att = torch.softmax(maps.flatten(2), dim=2).view(b, c, h, w)
        return torch.cat([avg, (att * xs).sum(dim=(2, 3)), (att * ys).sum(dim=(2, 3))], dim=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.pool(self.feature_maps(x))


def mlp(inp: int, hidden: int, out: int, layers: int = 2) -> nn.Sequential:
    mods: list[nn.Module] = []
    d = inp
    for _ in range(layers):
        mods += [nn.Linear(d, hidden), nn.ReLU()]
        d = hidden
    mods.append(nn.Linear(d, out))
    return nn.Sequential(*mods)


class HeadingFrame(nn.Module):
    """Horizontal vectors between the root frame and the tcp's *heading* frame (turned about world z with the tcp).

    The wrist camera turns with the gripper's yaw (up to 45 degrees as it squares to the dice), so an offset seen in
    the image is an offset in the heading frame: the actor predicts its position action there and this fixed
    rotation, from the tcp quaternion in the proprioception, turns it into the controller's root frame. Without
    it the network itself had to multiply image offsets by the yaw's cosine and sine, and cloned policies missed
    by centimetres.
    """

    def __init__(self, quat_index: int = -1):
        super().__init__()
        self.quat_index = quat_index  # where (qw, qx, qy, qz) of the tcp starts in the state; -1: off (identity)

    def cos_sin(self, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        i = self.quat_index
        w, x, y, z = state[:, i], state[:, i + 1], state[:, i + 2], state[:, i + 3]
        c, s = 1 - 2 * (y * y + z * z), 2 * (x * y + w * z)  # the tcp x axis in world: R[0, 0], R[1, 0]
        n = torch.sqrt(c * c + s * s).clamp(min=1e-6)
        return c / n, s / n

    def rotate(self, v: torch.Tensor, state: torch.Tensor, inverse: bool = False) -> torch.Tensor:
        """v [B, >=2]: its first two components turned by the heading (to root), or back (inverse)."""
        if self.quat_index < 0:
            return v
        c, s = self.cos_sin(state)
        if inverse:
            s = -s
        x, y = v[:, 0], v[:, 1]
        return torch.cat([torch.stack([c * x - s * y, s * x + c * y], dim=1), v[:, 2:]], dim=1)


class ResidualActor(nn.Module):
    """The cloned actor (``base``) plus a correction (``residual``) whose last layer starts at zero, so the pair
    computes what the clone computed. In fine-tuning only the correction learns (residual policy learning,
    Johannink et al. 2019; Silver et al. 2018): RL can add to the clone's behaviour but not erase it."""

    def __init__(self, base: nn.Sequential, residual: nn.Sequential):
        super().__init__()
        self.base, self.residual = base, residual
        nn.init.zeros_(residual[-1].weight)
        nn.init.zeros_(residual[-1].bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.base(x) + self.residual(x)


def keep_in_workspace(action: torch.Tensor, tcp_xyz: torch.Tensor, pos_bound: float, floor_z: float,
                      reach: float) -> torch.Tensor:
    """The workspace limits (``s2r.contract``) on a normalized action [B, >=3] from the tcp position [B, 3]: a
    target under the floor is raised to it, one beyond the reach pulled back along the ray from the base. Only
    the limited components change, so an action inside the workspace passes bit for bit. The simulator applies
    it to every executed action, ``policy.pt`` to what it emits."""
    out = action.clone()
    lowest = ((floor_z - tcp_xyz[:, 2]) / pos_bound).clamp(max=1.0)
    out[:, 2] = torch.maximum(out[:, 2], lowest)
    target = tcp_xyz + out[:, :3] * pos_bound
    dist = torch.linalg.vector_norm(target, dim=1)
    far = (dist > reach).unsqueeze(1)
    # branch-free (ONNX export traces it): the pulled-back target is computed for all, kept where too far
    pulled = target * (reach / dist.clamp(min=1e-9)).unsqueeze(1)
    back = ((pulled - tcp_xyz) / pos_bound).clamp(-1.0, 1.0)
    out[:, :3] = torch.where(far, back, out[:, :3])
    return out


def decide(mean: torch.Tensor) -> torch.Tensor:
    """The deterministic action: the mean clipped to [-1, 1], the gripper (last) a decision, +1 open or -1 close.

    BC regresses the gripper to labels of +1 and -1; where the image leaves it unsure the mean lies in between,
    a half-closed grip that holds nothing. Training samples keep the continuous value (PPO's log-probabilities).
    """
    a = mean.clamp(-1.0, 1.0)
    g = a[:, -1:]
    return torch.cat([a[:, :-1], torch.where(g >= 0, torch.ones_like(g), -torch.ones_like(g))], dim=1)


class ActorCritic(nn.Module):
    """Vision actor (image + proprioception) and a critic that may also see privileged state (asymmetric).

    The critic reads the encoder's features detached, so value regression never pulls the actor's features.
    """

    def __init__(self, state_dim: int, action_dim: int, priv_dim: int, image_size: int = 64, channels: int = 3,
                 hidden: int = 256, asymmetric_critic: bool = True, context_head: bool = False,
                 log_std_init: float = -3.5, heading_index: int = -1, pool: str = "keypoints",
                 residual_hidden: int = 0):
        super().__init__()
        self.preprocess = Preprocess(image_size, channels)
        self.encoder = Encoder(channels, pool=pool)
        f = self.encoder.out_dim
        self.actor: nn.Module = mlp(f + state_dim, hidden, action_dim)
        self.log_std = nn.Parameter(torch.full((action_dim,), log_std_init))
        self.asymmetric_critic = asymmetric_critic
        self.critic = mlp(f + state_dim + (priv_dim if asymmetric_critic else 0), hidden, 1)
        # context head (the seed's third trial): objectness and grippability from the image
        self.context = nn.Linear(f, 2) if context_head else None
        # auxiliary head: where the dice is relative to the tcp (a privileged label in training only); it
        # teaches the encoder to localize the dice far faster than the action loss alone
        self.aux = nn.Linear(f, 3)  # in the heading frame, as the camera sees it
        self.heading = HeadingFrame(heading_index)
        self.state_dim, self.action_dim, self.priv_dim = state_dim, action_dim, priv_dim
        if residual_hidden:  # built last, so the other modules start as they do without it (the same clone)
            self.actor = ResidualActor(self.actor, mlp(f + state_dim, residual_hidden, action_dim))
            self.actor.residual.requires_grad_(False)  # zero through cloning; it learns in fine-tuning alone

    @property
    def has_residual(self) -> bool:
        return isinstance(self.actor, ResidualActor)

    def tune_residual_only(self) -> None:
        """Fine-tuning of a residual actor: the encoder, the cloned actor and the auxiliary heads stay as cloned;
        the correction, the exploration noise and the critic learn."""
        self.requires_grad_(False)
        for m in (self.actor.residual, self.critic):
            m.requires_grad_(True)
        self.log_std.requires_grad_(True)

    def features(self, image: torch.Tensor) -> torch.Tensor:
        return self.encoder(self.preprocess(image))

    def actor_mean(self, feat: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """Normalized mean action in the controller's (root) frame; the network's own output is in the heading frame."""
        return self.heading.rotate(self.actor(torch.cat([feat, state], dim=1)), state)

    def value(self, feat: torch.Tensor, state: torch.Tensor, priv: Optional[torch.Tensor]) -> torch.Tensor:
        parts = [feat.detach(), state]
        if self.asymmetric_critic:
            assert priv is not None
            parts.append(priv)
        return self.critic(torch.cat(parts, dim=1)).squeeze(-1)

    def dist(self, feat: torch.Tensor, state: torch.Tensor) -> torch.distributions.Normal:
        mean = self.actor_mean(feat, state)
        return torch.distributions.Normal(mean, self.log_std.exp().expand_as(mean))

    def forward(self, image: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """Deterministic action (see decide)."""
        return decide(self.actor_mean(self.features(image), state))


@dataclass
class ModelConfig:
    """The policy's architecture (nested in TrainConfig; stored in checkpoints to rebuild the network)."""

    asymmetric_critic: bool = True
    """the critic also sees privileged state (dice pose, grasp); the actor never does"""
    context_head: bool = False
    """predict objectness and grippability from the image (loss weight context_coef)"""
    encoder_pool: Literal["keypoints", "moments", "avg"] = "keypoints"
    """the encoder's pooling: global average of its last maps plus per-map soft-argmax keypoints (or first
    moments, or the average alone)"""
    heading_frame: bool = True
    """the actor's position action (and the auxiliary target) in the tcp's heading frame, turned into the root
    frame from the proprioception's tcp quaternion (the camera turns with the gripper's yaw)"""
    log_std_init: float = -3.5
    """exploration noise, std 0.03 of the normalized action (4.5 mm a waypoint): the cloned policy's sampled
    rollouts succeeded 31% at std 0.1 and 63% at 0.05, against 86% with its mean action"""
    residual_hidden: int = 64
    """> 0: the actor is the cloned MLP plus a residual MLP of this width whose output starts at zero; fine-tuning
    trains only the residual (and the critic, and the noise), the encoder and the clone stay as cloned, so RL
    cannot unlearn the clone (0: the whole network fine-tunes, the recipe until 2026-12-17)"""


def build_agent(model: ModelConfig, image_size: int, use_depth: bool) -> ActorCritic:
    """The network of a config, with the contract's layouts for its input and output sizes."""
    return ActorCritic(
        state_dim=len(contract.STATE), action_dim=len(contract.ACTION), priv_dim=len(contract.PRIV),
        image_size=image_size, channels=4 if use_depth else 3, asymmetric_critic=model.asymmetric_critic,
        context_head=model.context_head, log_std_init=model.log_std_init, pool=model.encoder_pool,
        heading_index=contract.STATE.index("tcp_pose.qw") if model.heading_frame else -1,
        residual_hidden=model.residual_hidden)


def image_input(obs: dict[str, torch.Tensor]) -> torch.Tensor:
    """The policy's camera input from an observation batch: RGB, or RGB + depth (mm) as a 4th channel."""
    if "depth" in obs:
        return torch.cat([obs["rgb"].to(torch.int32), obs["depth"].to(torch.int32)], dim=-1)
    return obs["rgb"]
