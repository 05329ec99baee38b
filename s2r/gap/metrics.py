"""Sim-to-real gap metrics in the policy's own feature space, numpy only (runs on a robot's computer).

- Fréchet distance between Gaussians fitted to sim and real encoder features (FID's formula, our encoder).
- KID: the unbiased squared MMD with the cubic polynomial kernel (Bińkowski et al. 2018), on the same features.
- Per-frame OOD score: Mahalanobis distance to the sim features (covariance ridge-regularized, so a few hundred
  frames suffice), divided by the sim frames' own 99th percentile of it (score > 1: the frame lies further out
  than 99% of simulated frames).
- Colour: per-channel mean / std and histogram distance (1 - intersection) against simulated frames.
- Actions: per-dimension 1-D Wasserstein distance between real-frame and sim-frame actions, in units of the
  sim actions' standard deviation.
- Open loop, where the log holds the actions a person (or the expert) sent with each frame: the policy's action
  against the logged one on the same frame, as a mean error, a tcp position error in metres, the share of frames
  whose open/close decision differs, and the share of *misses* (position off by more than ``MISS_TOLERANCE_M`` or
  the gripper decision wrong): a closed-loop grasp fails on one bad decision near the dice, not on the mean.
  Where the log's joint states give the tcp's orientation, also the *pad misses*: the same error resolved on the
  gripper's axes, with the tolerance the fingers have along each (tight across the pads and in height, the open
  stroke's slack along the closing axis). And the *premature closes*: the policy closing the gripper where the log
  keeps it open, which no later look undoes.
- Test-time augmentation (label-free, policy-sensitive): how far the policy's action moves when its input frame is
  perturbed a little (seeded pixel noise, a dimmer exposure): a look the policy has learned to read gives the same
  action through such perturbations; one it reads near the edge of what it knows does not.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from s2r import contract
from s2r.contract import GRIPPER


def _sqrtm_psd(a: np.ndarray) -> np.ndarray:
    w, v = np.linalg.eigh((a + a.T) / 2)
    return (v * np.sqrt(np.clip(w, 0, None))) @ v.T


def frechet(mu1: np.ndarray, cov1: np.ndarray, mu2: np.ndarray, cov2: np.ndarray) -> float:
    """||mu1 - mu2||^2 + Tr(C1 + C2 - 2 (C1^1/2 C2 C1^1/2)^1/2)."""
    s1 = _sqrtm_psd(cov1)
    covmean = _sqrtm_psd(s1 @ cov2 @ s1)
    return float(max(0.0, np.sum((mu1 - mu2) ** 2) + np.trace(cov1) + np.trace(cov2) - 2 * np.trace(covmean)))


def _poly(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return (x @ y.T / x.shape[1] + 1.0) ** 3


def kid(x: np.ndarray, y: np.ndarray, subsets: int = 20, subset_size: int = 256, seed: int = 0) -> tuple[float, float]:
    """Mean and std over subsets of the unbiased MMD^2 (needs at least 2 samples on each side)."""
    m = min(len(x), len(y), subset_size)
    if m < 2:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    vals = []
    for _ in range(subsets):
        a = x[rng.choice(len(x), m, replace=False)]
        b = y[rng.choice(len(y), m, replace=False)]
        kxx, kyy, kxy = _poly(a, a), _poly(b, b), _poly(a, b)
        mmd = ((kxx.sum() - np.trace(kxx)) + (kyy.sum() - np.trace(kyy))) / (m * (m - 1)) - 2 * kxy.mean()
        vals.append(mmd)
    return float(np.mean(vals)), float(np.std(vals))


class OODScorer:
    """Mahalanobis distance to the sim feature distribution, in units of its 99th percentile on sim frames."""

    def __init__(self, mean: np.ndarray, cov: np.ndarray, sim_sample: np.ndarray, ridge: float = 0.05):
        d = cov.shape[0]
        reg = cov + ridge * (np.trace(cov) / d + 1e-12) * np.eye(d)
        self.mean, self.prec = mean, np.linalg.inv(reg)
        self.ref = float(np.percentile(self.distance(sim_sample), 99)) if len(sim_sample) else 1.0

    def distance(self, f: np.ndarray) -> np.ndarray:
        z = f - self.mean
        return np.sqrt(np.einsum("ij,jk,ik->i", z, self.prec, z).clip(min=0))

    def __call__(self, f: np.ndarray) -> np.ndarray:
        return self.distance(f) / max(self.ref, 1e-9)


def wasserstein_1d(a: np.ndarray, b: np.ndarray, n: int = 200) -> float:
    """W1 between two 1-D samples through their quantile functions."""
    if len(a) == 0 or len(b) == 0:
        return float("nan")
    q = (np.arange(n) + 0.5) / n
    return float(np.mean(np.abs(np.quantile(a, q) - np.quantile(b, q))))


def color_gap(real_hist: np.ndarray, sim_hist: np.ndarray, real_mean: np.ndarray, real_std: np.ndarray,
              sim_mean: np.ndarray, sim_std: np.ndarray) -> dict:
    rh = real_hist / np.maximum(real_hist.sum(1, keepdims=True), 1)
    sh = sim_hist / np.maximum(sim_hist.sum(1, keepdims=True), 1)
    inter = np.minimum(rh, sh).sum(1)
    return dict(real_mean=real_mean.tolist(), sim_mean=sim_mean.tolist(), real_std=real_std.tolist(),
                sim_std=sim_std.tolist(), hist_distance=(1 - inter).tolist(),
                mean_shift=float(np.abs(real_mean - sim_mean).mean()))


ACTION_STD_FLOOR = 0.05
"""the smallest sim spread an action gap is measured in (normalized units; the range is 2): a dimension the policy
holds still in simulation (a gripper kept open) would otherwise turn any real movement into a gap of 10^4"""


def action_gap(real: np.ndarray, sim: np.ndarray, names: Optional[list[str]] = None) -> dict:
    std = np.maximum(sim.std(0), ACTION_STD_FLOOR)
    w = [wasserstein_1d(real[:, i], sim[:, i]) / std[i] for i in range(sim.shape[1])]
    names = names or [f"a{i}" for i in range(sim.shape[1])]
    return dict(w1_over_sim_std=dict(zip(names, [float(v) for v in w])), mean_w1_over_sim_std=float(np.nanmean(w)),
                real_mean=real.mean(0).tolist(), sim_mean=sim.mean(0).tolist())


# a miss: the tcp target off by more than the dice's half-edge (the default dice is 2 cm), where fingers closing
# on it start to graze a face instead of straddling it
MISS_TOLERANCE_M = 0.01
REL_TOLERANCE = 0.2
"""rel_miss_fraction's tolerance grows by this share of the commanded move's length (m per m)"""
CLOSING_SLACK_M = (GRIPPER.stroke - 2 * MISS_TOLERANCE_M) / 2
"""the pad misses' tolerance along the fingers' closing axis (tcp y): the open fingers straddle the default dice
with this much to spare on either side, so an error along it is closed away, not missed"""


def open_loop_agreement(policy: np.ndarray, logged: np.ndarray, scale: np.ndarray,
                        tolerance_m: float = MISS_TOLERANCE_M, tcp_quat: Optional[np.ndarray] = None,
                        views: Optional[np.ndarray] = None) -> dict:
    """Policy vs logged actions on the same frames (in time order), both in physical units (m, rad, gripper
    command) with the contract's action layout (ee.dx..drz, gripper): per-dimension mean error over the action
    scale, the tcp position error (m), the gripper decisions' disagreement and the miss fraction; and the same
    position error and miss fraction on the *slide* frames alone (``slide_*``, None where the log has none). Two
    misses that weigh frames by what the closed loop can still correct (docs/decisions.md, 2026-12-18):
    ``rel_miss_fraction`` widens the tolerance by REL_TOLERANCE of the commanded move (an error on a long move is
    looked at again from nearer), ``late_miss_fraction`` counts the frames from the slide on (the slide, the close
    and the lift: no later look corrects them), ``early_miss_fraction`` the frames before (the approach, which the
    closed loop looks at again: the calibration weighs the two, ``weighted_miss_*``). With the frames' tcp
    orientation (``tcp_quat``, w x y z, from the log's joint states; NaN rows where a frame had none) the same three
    are also counted as *pad misses* (``pad_*``, see ``pad_misses``), and as the mean *pad excess* (how far beyond
    the pads' tolerance: ``pad_error_ratio``). With ``views`` [N, V, action] (the policy's actions on the frames'
    perturbed copies, tta_views) the pad misses are also counted *robustly* (``tta_pad_*``): a frame misses where
    the action on it or on any of its copies misses: a decision a little pixel noise turns is a coin toss in the
    closed loop, whose every frame carries its own noise; and *graded* (``tta_graded_pad_miss``): half a miss where
    the worst of them lies beyond the pads' tolerance, a whole one beyond twice it or with a gripper flip. And the
    *premature closes* (premature_closes)."""
    err = np.abs(policy / scale - logged / scale).mean(0)
    pos = np.linalg.norm(policy[:, :3] - logged[:, :3], axis=1)
    grip = np.sign(policy[:, -1]) != np.sign(logged[:, -1])
    miss = (pos > tolerance_m) | grip
    slide = slide_frames(logged[:, -1])
    late = slide | (logged[:, -1] < 0)
    rel = (pos > tolerance_m + REL_TOLERANCE * np.linalg.norm(logged[:, :3], axis=1)) | grip
    pad = _pad_fractions(policy, logged, tcp_quat, grip, late, tolerance_m, views)
    return dict(**pad, **premature_closes(policy, logged, slide, views), per_dim=err, mean=float(err.mean()),
                position_error_m=float(pos.mean()),
                gripper_disagreement=float(grip.mean()), miss_fraction=float(miss.mean()),
                rel_miss_fraction=float(rel.mean()), late_miss_fraction=_mean_over(miss, late),
                early_miss_fraction=_mean_over(miss, ~late), slide_frames=int(slide.sum()),
                slide_error_m=_mean_over(pos, slide), slide_miss_fraction=_mean_over(miss, slide))


def premature_closes(policy: np.ndarray, logged: np.ndarray, slide: np.ndarray,
                     views: Optional[np.ndarray] = None) -> dict:
    """The share of the frames on which the log keeps the gripper open, the ``slide`` frames excepted (closing there
    is one step early), where the policy closes it (``premature_close_fraction``), or the policy or any of its
    perturbed copies does (``tta_premature_close_fraction``, None without ``views``): fingers closed on air do not
    reopen in the closed loop, whatever the next look sees (docs/decisions.md, 2026-12-22)."""
    frames = (logged[:, -1] > 0) & ~slide
    closes = policy[:, -1] < 0
    out = dict(premature_close_fraction=_mean_over(closes, frames), tta_premature_close_fraction=None)
    if views is not None:
        out["tta_premature_close_fraction"] = _mean_over(closes | (np.asarray(views)[:, :, -1] < 0).any(1), frames)
    return out


def _mean_over(x: np.ndarray, frames: np.ndarray) -> Optional[float]:
    """The mean of ``x`` on the selected frames; None where none is selected."""
    return float(x[frames].mean()) if frames.any() else None


PAD_KEYS = ("pad_miss_fraction", "late_pad_miss_fraction", "early_pad_miss_fraction", "pad_excess", "late_pad_excess",
            "early_pad_excess")
TTA_PAD_KEYS = ("tta_pad_miss_fraction", "late_tta_pad_miss_fraction", "early_tta_pad_miss_fraction",
                "late_tta_graded_pad_miss", "early_tta_graded_pad_miss")


def _pad_fractions(policy, logged, tcp_quat, grip, late, tolerance_m, views=None) -> dict:
    """The pad misses and excess on the frames whose tcp orientation is known, and (with ``views``) the robust ones."""
    known = None if tcp_quat is None else np.isfinite(np.asarray(tcp_quat, np.float64)).all(1)
    if known is None or not known.any():
        return dict.fromkeys(PAD_KEYS + TTA_PAD_KEYS)
    quat, ref, late, grip = np.asarray(tcp_quat)[known], logged[known], late[known], grip[known]
    ratio = pad_error_ratio(policy[known, :3] - ref[:, :3], quat, tolerance_m)
    miss = (ratio > 1) | grip
    # how far beyond the pads' tolerance, in doublings of it; a wrong open/close decision counts as one
    excess = np.log2(np.maximum(ratio, 1.0)) + grip
    out = dict(zip(PAD_KEYS, (float(miss.mean()), _mean_over(miss, late), _mean_over(miss, ~late),
                              float(excess.mean()), _mean_over(excess, late), _mean_over(excess, ~late))))
    if views is None:
        return {**out, **dict.fromkeys(TTA_PAD_KEYS)}
    worst, flip = ratio, grip
    for a in np.moveaxis(np.asarray(views)[known], 1, 0):  # the worst of the frame and its perturbed copies
        worst = np.maximum(worst, pad_error_ratio(a[:, :3] - ref[:, :3], quat, tolerance_m))
        flip = flip | (np.sign(a[:, -1]) != np.sign(ref[:, -1]))
    miss = (worst > 1) | flip
    # half a miss beyond the pads' tolerance, a whole one beyond twice it: a policy that misses on nearly every frame
    # (a robust miss saturates there) still has looks it misses by less
    graded = np.where(flip | (worst > 2), 1.0, np.where(worst > 1, 0.5, 0.0))
    return {**out, **dict(zip(TTA_PAD_KEYS, (float(miss.mean()), _mean_over(miss, late), _mean_over(miss, ~late),
                                             _mean_over(graded, late), _mean_over(graded, ~late))))}


def pad_misses(err_base: np.ndarray, tcp_quat: np.ndarray, tolerance_m: float = MISS_TOLERANCE_M) -> np.ndarray:
    """Per frame, whether a tcp target error (base frame, m) misses the way the fingers do: more than
    ``tolerance_m`` across the pads (tcp x) or in height (tcp z), more than CLOSING_SLACK_M along the closing axis
    (tcp y). The isotropic miss counts a centimetre along the closing axis, which the open fingers close away,
    as much as one across the pads, which puts the dice beside them."""
    return pad_error_ratio(err_base, tcp_quat, tolerance_m) > 1


def pad_error_ratio(err_base: np.ndarray, tcp_quat: np.ndarray, tolerance_m: float = MISS_TOLERANCE_M) -> np.ndarray:
    """Per frame, the error on the gripper's axes over what the fingers tolerate along each (pad_misses), the
    largest of the three: above 1 a pad miss. Its log2 beyond 1 is the *pad excess*: a miss fraction saturates for
    a policy that misses on every frame in every look; how far it misses still orders its looks."""
    # the tcp's axes in the base frame (the columns of its rotation matrix), then the error along each
    axes = contract.quat_matrix(tcp_quat)
    e = np.asarray(err_base, np.float64)
    ex, ey, ez = (np.abs((e * axes[:, :, i]).sum(1)) for i in range(3))
    return np.maximum(np.maximum(ex, ez) / tolerance_m, ey / CLOSING_SLACK_M)


def slide_frames(gripper: np.ndarray) -> np.ndarray:
    """The frames whose logged command keeps the gripper open while the next one closes it: the waypoint that
    puts the open fingers around the dice, the decision a grasp stands or falls by. Far from the dice an error
    of centimetres is corrected by the decisions after it; this one's is not (a close across the fingers'
    axis more than ~1.4 cm off misses: docs/decisions.md, 2026-12-17 night)."""
    g = np.asarray(gripper)
    out = np.zeros(len(g), bool)
    out[:-1] = (g[:-1] > 0) & (g[1:] < 0)
    return out


def feature_gap(real: np.ndarray, ref: dict) -> dict:
    """Fréchet distance and KID of real features against the bundle's sim_reference."""
    mu_s, cov_s, sample = ref["feature_mean"], ref["feature_cov"], ref["feature_sample"]
    mu_r = real.mean(0)
    cov_r = np.cov(real, rowvar=False) if len(real) > 1 else np.zeros_like(cov_s)
    k, k_std = kid(real, sample)
    # the sim-vs-sim baseline: what two halves of simulated frames score against each other
    half = len(sample) // 2
    base = frechet(sample[:half].mean(0), np.cov(sample[:half], rowvar=False), sample[half:].mean(0),
                   np.cov(sample[half:], rowvar=False)) if half > 2 else float("nan")
    undefined = {}
    if not np.isfinite(k):
        undefined["kid"] = "KID needs two or more frames"
    if not np.isfinite(base):
        undefined["frechet_sim_baseline"] = "the sim reference holds too few frames for a baseline"
    fin = lambda x: float(x) if np.isfinite(x) else None  # noqa: E731  (strict JSON: null, with the reason below)
    return dict(frechet=fin(frechet(mu_r, cov_r, mu_s, cov_s)), kid=fin(k), kid_std=fin(k_std),
                frechet_sim_baseline=fin(base), frames_used=int(len(real)), undefined=undefined or None,
                note=None if len(real) > 1 else "one frame: Fréchet uses a zero covariance for it, KID needs two or more")


class ColorStats:
    """Per-channel colour statistics of uint8 RGB frames, accumulated batch by batch: a 32-bin histogram, the
    mean and the std (0-1). One definition for the simulated reference (export) and the logs (replay)."""

    BINS = 32

    def __init__(self):
        self.hist = np.zeros((3, self.BINS), np.int64)
        self.sum, self.sq, self.n = np.zeros(3), np.zeros(3), 0

    def update(self, rgb: np.ndarray) -> None:
        """rgb uint8 [..., 3]."""
        for c in range(3):
            ch = rgb[..., c]
            self.hist[c] += np.bincount((ch.reshape(-1) // (256 // self.BINS)).astype(np.int64), minlength=self.BINS)
            x = ch.astype(np.float64) / 255.0
            self.sum[c] += x.sum()
            self.sq[c] += (x * x).sum()
        self.n += int(np.prod(rgb.shape[:-1]))

    @property
    def mean(self) -> np.ndarray:
        return self.sum / max(self.n, 1)

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.maximum(self.sq / max(self.n, 1) - self.mean ** 2, 0))

    def gap_to(self, ref: dict) -> dict:
        return color_gap(self.hist, ref["color_hist"], self.mean, self.std, ref["color_mean"], ref["color_std"])


TTA_NOISE = 8.0
"""the pixel noise view's std (0-255 units)"""
TTA_DIM = 0.8
"""the dim view's gain on every pixel"""
TTA_VIEWS = ("noise", "dim")


def tta_views(images: np.ndarray, stamps) -> dict:
    """The perturbed copies of a batch of uint8 frames [N, H, W, C] the policy is asked again on: ``noise`` adds
    N(0, TTA_NOISE) per pixel, seeded by each frame's stamp (ns; the same frame gets the same noise whatever the
    batch it came in), ``dim`` scales the exposure by TTA_DIM."""
    x = images.astype(np.float32)
    noise = np.stack([np.random.default_rng([int(t) & 0xFFFFFFFF, int(t) >> 32]).normal(0.0, TTA_NOISE, x.shape[1:])
                      for t in stamps]).astype(np.float32) if len(x) else np.zeros_like(x)
    return dict(noise=np.clip(np.round(x + noise), 0, 255).astype(np.uint8),
                dim=np.clip(np.round(x * TTA_DIM), 0, 255).astype(np.uint8))


def tta_frame_stats(base: np.ndarray, views: np.ndarray, tolerance_m: float = MISS_TOLERANCE_M) -> tuple:
    """Per frame and view (``views`` [frames, views, action], views in TTA_VIEWS order): how far the tcp target of
    the action on the perturbed frame lies from the one on the frame itself (m), and whether that *misses* it (moved
    by more than ``tolerance_m``, or the gripper decision flipped). Actions in physical units with the contract's
    layout (ee.dx, ee.dy, ee.dz first, the gripper last)."""
    shift = np.linalg.norm(views[:, :, :3] - base[:, None, :3], axis=2)
    flip = np.sign(views[:, :, -1]) != np.sign(base[:, None, -1])
    return shift, (shift > tolerance_m) | flip


def tta_summary(shift_m: np.ndarray, miss: np.ndarray) -> dict:
    """The topic's test-time augmentation figures from per-frame, per-view misses and tcp shifts (m)."""
    return dict(miss_fraction=float(miss.mean()), shift_m=float(shift_m.mean()),
                per_view={v: dict(miss_fraction=float(miss[:, i].mean()), shift_m=float(shift_m[:, i].mean()))
                          for i, v in enumerate(TTA_VIEWS)},
                views=dict(noise_std=TTA_NOISE, dim_gain=TTA_DIM),
                note=f"the policy asked again on each frame with pixel noise (std {TTA_NOISE:g}/255) and dimmed "
                     f"x{TTA_DIM:g}: miss_fraction, the share of (frame, view) whose tcp target moves by more than "
                     f"{MISS_TOLERANCE_M * 100:g} cm or whose gripper decision flips; shift_m, the mean move")
