"""The replay report's pictures (matplotlib, PNG) and its markdown."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from s2r.io import savefig


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save_grid(plt, fig, axes, row_labels, title: str, path: Path) -> str:
    """Label the rows of an image grid, drop the ticks, title it and save it."""
    for row, label in zip(axes, row_labels):
        row[0].set_ylabel(label, fontsize=9)
        for ax in row:
            ax.set_xticks([])
            ax.set_yticks([])
    fig.suptitle(title, fontsize=9)
    savefig(fig, path)
    plt.close(fig)
    return str(path)


def frames_figure(samples, plan, sim_frames: np.ndarray, path: Path, topic: str) -> str:
    """Real frames (crop box drawn), the policy's input view of them, and simulated frames."""
    plt = _plt()
    n = max(1, min(6, len(samples)))
    fig, axes = plt.subplots(3, n, figsize=(2.2 * n, 6.9), squeeze=False)
    for j in range(n):
        ax = axes[0][j]
        if j < len(samples):
            orig, view, scale = samples[j]
            ax.imshow(orig)
            if plan is not None:
                x0, y0, x1, y1 = (v * scale for v in (plan.x0, plan.y0, plan.x1, plan.y1))
                ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, color="yellow", lw=1.5))
            axes[1][j].imshow(view, interpolation="nearest")
        if j < len(sim_frames):
            axes[2][j].imshow(sim_frames[j], interpolation="nearest")
    return _save_grid(plt, fig, axes, ("real frame (crop)", "policy input (real)", "simulated (training DR)"),
                      f"{topic}: real frames beside simulated ones", path)


def grad_cam(module, images: torch.Tensor, state: torch.Tensor, priv: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """Grad-CAM at the encoder's last feature maps, for the actor (translation magnitude) and the critic (value)."""
    with torch.enable_grad():
        maps = module.feature_maps(images).detach().requires_grad_(True)
        a = module.head(maps, state)
        g_actor, = torch.autograd.grad(a[:, :3].norm(dim=1).sum(), maps)
        maps2 = maps.detach().requires_grad_(True)
        v = module.value_from_maps(maps2, state, priv)
        g_critic, = torch.autograd.grad(v.sum(), maps2)

    def cam(g, m):
        w = g.mean(dim=(2, 3), keepdim=True)
        c = torch.relu((w * m).sum(1))
        c = c / c.flatten(1).max(1)[0].clamp(min=1e-9)[:, None, None]
        return torch.nn.functional.interpolate(c[:, None], size=images.shape[1:3], mode="bilinear",
                                               align_corners=False)[:, 0].detach().numpy()

    return cam(g_actor, maps.detach()), cam(g_critic, maps2.detach())


def cam_figure(module, views: list, state: torch.Tensor, priv_mean: np.ndarray, path: Path, topic: str) -> str:
    plt = _plt()
    n = max(1, len(views))
    imgs = torch.from_numpy(np.stack(views)) if views else torch.zeros((1, 64, 64, 3), dtype=torch.uint8)
    st = state.expand(len(imgs), -1)
    pr = torch.as_tensor(priv_mean, dtype=torch.float32).expand(len(imgs), -1)
    ca, cc = grad_cam(module, imgs, st, pr)
    fig, axes = plt.subplots(3, n, figsize=(2.2 * n, 6.9), squeeze=False)
    for j in range(n):
        img = imgs[j].numpy()
        axes[0][j].imshow(img, interpolation="nearest")
        axes[1][j].imshow(img, interpolation="nearest")
        axes[1][j].imshow(ca[j], cmap="jet", alpha=0.5)
        axes[2][j].imshow(img, interpolation="nearest")
        axes[2][j].imshow(cc[j], cmap="jet", alpha=0.5)
    return _save_grid(plt, fig, axes, ("policy input", "actor Grad-CAM", "critic Grad-CAM"),
                      f"{topic}: where the networks look (critic's privileged inputs at their sim mean)", path)


def ood_figure(t: np.ndarray, ood: np.ndarray, path: Path, topic: str) -> str:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 2.6))
    ax.plot(t, ood, ".-" if len(t) < 50 else "-", lw=1)
    ax.axhline(1.0, color="red", ls="--", lw=1, label="99th percentile of sim frames")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("OOD score")
    ax.set_title(f"{topic}: per-frame out-of-distribution score", fontsize=10)
    ax.legend(fontsize=8)
    savefig(fig, path)
    plt.close(fig)
    return str(path)


def actions_figure(t: np.ndarray, real: np.ndarray, sim: np.ndarray, names: list[str], path: Path, topic: str) -> str:
    plt = _plt()
    d = real.shape[1]
    fig, axes = plt.subplots(2, d, figsize=(2.2 * d, 4.6), squeeze=False)
    for i in range(d):
        axes[0][i].plot(t, real[:, i], ".-" if len(t) < 50 else "-", lw=1)
        axes[0][i].set_title(names[i], fontsize=9)
        axes[0][i].set_ylim(-1.05, 1.05)
        bins = np.linspace(-1, 1, 21)
        axes[1][i].hist(sim[:, i], bins=bins, alpha=0.5, density=True, label="sim")
        axes[1][i].hist(real[:, i], bins=bins, alpha=0.5, density=True, label="real")
        if i == 0:
            axes[0][i].set_ylabel("action (normalized)\nover time (s)", fontsize=8)
            axes[1][i].set_ylabel("distribution", fontsize=8)
            axes[1][i].legend(fontsize=7)
    fig.suptitle(f"{topic}: policy actions on real frames vs on simulated frames", fontsize=10)
    fig.tight_layout()
    savefig(fig, path)
    plt.close(fig)
    return str(path)


def markdown_report(report: dict) -> str:
    lines = ["# s2r replay report", "", f"Policy: `{report['policy']}` (sha256 `{report['policy_sha256'][:12]}...`)",
             f"Frames: {report['frames']} in {report['seconds']:.1f} s"
             + (f" ({report['frames_per_s']:.0f} frames/s)" if report.get("frames_per_s") else ""), "",
             "How to read it: **Fréchet** and **KID** compare the policy encoder's features on these frames with "
             "those on simulated frames under the training randomization (0 = indistinguishable; the sim-vs-sim "
             "baseline shows the noise floor). An **OOD score** above 1 means a frame lies further from the "
             "simulated frames than 99% of them do. **Action W1** is how far the actions on real frames are "
             "distributed from those on simulated frames, in sim standard deviations.", ""]
    for e in report.get("errors", []):
        lines += [f"- **{e['file']}**: {e['error']}"]
    for f in report["files"]:
        lines += ["", f"## {f['file']}", ""]
        if f.get("truncated"):
            lines += [f"**Truncated**: read up to the cut ({f.get('truncation')}).", ""]
        lines += ["| topic | encoding | frames | failed | Fréchet (sim baseline) | KID | OOD mean / >1 | action W1 |",
                  "|---|---|---|---|---|---|---|---|"]
        for t in f["topics"]:
            g = t.get("gap")
            if g:
                lines.append(f"| `{t['topic']}` | {t['encoding']} | {t['frames']} | {t['failed_frames']} | "
                             f"{g['frechet']:.2f} ({g['frechet_sim_baseline']:.2f}) | {g['kid']:.4f} | "
                             f"{g['ood']['mean']:.2f} / {g['ood']['fraction_over_1']:.0%} | "
                             f"{g['actions']['mean_w1_over_sim_std']:.2f} |")
            else:
                why = t.get("error") or (t.get("depth") or {}).get("note", "")
                lines.append(f"| `{t['topic']}` | {t['encoding']} | {t['frames']} | {t['failed_frames']} | {why} | | | |")
        for t in f["topics"]:
            if t.get("figures"):
                lines += ["", f"### `{t['topic']}`", "", f"Crop: {t['crop']['note']}", ""]
                lines += [f"![{k}]({v})" for k, v in t["figures"].items()]
    return "\n".join(lines) + "\n"
