"""What the learner sees of GraspDice-v1: a flat dict of numpy arrays, the same on every backend.

    rgb     uint8 [H, W, 3]      the wrist camera (what a robot logs)
    depth   uint16 [H, W, 1]     depth in mm (only with rgbd)
    state   float32 [16]         proprioception a real Gen3 reports (contract.STATE)
    priv    float32 [14]         privileged state for the asymmetric critic, never the actor's input (contract.PRIV)
    expert  float32 [7]          the scripted expert's action here (BC labels, teacher interventions; contract.ACTION)
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from s2r import contract

INFO_KEYS = ("success", "is_grasped", "dice_visible", "grasp_air")


class TrainObs(gym.Wrapper):
    """GraspDice-v1 (rgb/rgbd obs, one CPU env) -> the flat observation above; scalar infos only."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        from s2r.tasks import DiceExpert

        self.expert = DiceExpert(env)
        u = env.unwrapped
        cam = u.hand_camera.config
        self.use_depth = "depth" in u.obs_mode
        spaces = dict(
            rgb=gym.spaces.Box(0, 255, (cam.height, cam.width, 3), np.uint8),
            state=gym.spaces.Box(-np.inf, np.inf, (len(contract.STATE),), np.float32),
            priv=gym.spaces.Box(-np.inf, np.inf, (len(contract.PRIV),), np.float32),
            expert=gym.spaces.Box(-1, 1, (len(contract.ACTION),), np.float32),
        )
        if self.use_depth:
            spaces["depth"] = gym.spaces.Box(0, 65535, (cam.height, cam.width, 1), np.uint16)
        self.observation_space = gym.spaces.Dict(spaces)
        a, n = env.action_space, len(contract.ACTION)
        self.action_space = gym.spaces.Box(a.low.reshape(-1)[-n:], a.high.reshape(-1)[-n:], dtype=np.float32)

    def _obs(self, obs: dict, info: dict) -> dict:
        cam = obs["sensor_data"]["hand_camera"]
        out = dict(
            rgb=cam["rgb"][0].cpu().numpy(),
            state=contract.state_vector(obs["agent"]["qpos"][0].cpu().numpy(), obs["extra"]["tcp_pose"][0].cpu().numpy()),
            priv=info["privileged_state"][0].cpu().numpy().astype(np.float32),
            expert=self.expert.act()[0].cpu().numpy().astype(np.float32),
        )
        if self.use_depth:
            out["depth"] = cam["depth"][0].cpu().numpy().astype(np.uint16)
        return out

    def _info(self, info: dict) -> dict:
        out = {k: bool(info[k][0]) for k in INFO_KEYS if k in info}
        rs = self.env.unwrapped.randomizer
        if rs is not None and rs.last and "adr" in rs.last[0]:
            out["adr_param"] = rs.last[0]["adr"]["param"]
            out["adr_side"] = rs.last[0]["adr"]["side"]
        return out

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        out = self._obs(obs, info)
        if self._film is not None:
            self._open_reel(seed is not None, out["rgb"])
        return out, self._info(info)

    def step(self, action):
        obs, reward, term, trunc, info = self.env.step(np.asarray(action, np.float32)[None])
        out = (self._obs(obs, info), float(reward[0]), bool(term[0]), bool(trunc[0]), self._info(info))
        if self._reel_open:
            reel = self._film[-1]
            reel["decisions"] += 1
            reel["frames"] += self._tagged(reel["decisions"], np.asarray(action, np.float32), out[0]["rgb"])
            if out[2] or out[3]:
                reel["success"] = out[4].get("success", False)
        return out

    # filming (s2r eval --video), through AsyncVectorEnv.call()
    _film, _fps = None, 0.0

    @property
    def _reel_open(self) -> bool:
        """An evaluated episode is being filmed: its reel has no outcome yet."""
        return bool(self._film) and self._film[-1]["success"] is None

    def film(self, fps: float) -> bool:
        """Start (fps > 0) or stop collecting reels: per episode, frames tagged (decision, action)."""
        self.env.unwrapped.film(fps)
        self._film, self._fps = ([] if fps else None), fps
        return True

    def _open_reel(self, seeded: bool, rgb: np.ndarray) -> None:
        """A seeded reset starts an evaluated episode's reel with its first frame. The vector env's seedless
        auto-reset starts an episode no evaluation counts (this worker waits for the others' episodes to end):
        rendering its frames would cost as much as filming the real ones, so none are."""
        u = self.env.unwrapped
        u.film(self._fps if seeded else 0)
        u.film_frames = []
        if seeded:
            u.film_frame(render_wrist=False)  # the reset's observation is the wrist view
            self._film.append(dict(frames=self._tagged(0, None, rgb), success=None, decisions=0))

    def take_film(self) -> list:
        """The reels of the episodes ended since the last call (one in progress stays)."""
        if self._film is None:
            return []
        cut = len(self._film) - (1 if self._reel_open else 0)
        done, self._film = self._film[:cut], self._film[cut:]
        return done

    def _tagged(self, decision: int, action, rgb: np.ndarray) -> list:
        """The frames filmed since the last call, tagged; the one at the decision shows the observation ``rgb``."""
        u = self.env.unwrapped
        frames, u.film_frames = u.film_frames, []
        return [(decision, action, rgb if w is None else w, t) for w, t in frames]

    # called by the learner through AsyncVectorEnv.call()
    def env_info(self) -> dict:
        """What an exported policy's metadata needs from the simulator (the nominal FOV: the camera axis
        randomizes the rendered one around it)."""
        u = self.env.unwrapped
        return dict(control_freq=float(u.control_freq), sim_freq=float(u.sim_freq), fovy=float(u.hand_camera.config.fov),
                    control_mode=u.agent.control_mode)

    def set_adr_state(self, state: dict) -> bool:
        rs = self.env.unwrapped.randomizer
        if rs is None or rs.adr is None:
            return False
        rs.adr.load_state_dict(state)
        return True

    def enable_adr(self, params, cfg_dict: dict, state: dict | None = None) -> bool:
        from s2r.randomizers import ADR
        from s2r.randomizers.adr import ADRConfig

        rs = self.env.unwrapped.randomizer
        if rs is None:
            return False
        rs.adr = ADR(rs, params=params, cfg=ADRConfig(**cfg_dict))
        if state:
            rs.adr.load_state_dict(state)
        return True
