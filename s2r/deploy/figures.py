"""The replay report's pictures (PNG, drawn with numpy and OpenCV: see plot.py) and its markdown."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

TILE = 160  # px per tile in the image grids


def _tile(img: np.ndarray, size: int = TILE) -> np.ndarray:
    """An RGB (or grey) uint8 image fitted into a size x size tile (aspect kept, letterboxed)."""
    import cv2

    img = np.asarray(img)
    if img.ndim == 2 or img.shape[2] == 1:
        img = np.repeat(img.reshape(img.shape[0], img.shape[1], 1), 3, 2)
    img = img[..., :3].astype(np.uint8)
    h, w = img.shape[:2]
    k = size / max(h, w)
    interp = cv2.INTER_NEAREST if k >= 1 else cv2.INTER_AREA
    small = cv2.resize(img, (max(1, round(w * k)), max(1, round(h * k))), interpolation=interp)
    out = np.full((size, size, 3), 255, np.uint8)
    y0, x0 = (size - small.shape[0]) // 2, (size - small.shape[1]) // 2
    out[y0:y0 + small.shape[0], x0:x0 + small.shape[1]] = small
    return out


def _grid(rows: list[list[np.ndarray]], row_labels, title: str, path: Path) -> str:
    """Image rows as one PNG (numpy + OpenCV: a 3x6 matplotlib grid cost seconds to lay out), labelled."""
    import cv2

    from s2r.io import write_png

    n = max(len(r) for r in rows)
    label_w, head = 150, 28
    canvas = np.full((head + len(rows) * (TILE + 4), label_w + n * (TILE + 4), 3), 255, np.uint8)
    cv2.putText(canvas, title[:120], (6, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    for i, (row, label) in enumerate(zip(rows, row_labels)):
        y = head + i * (TILE + 4)
        for k, line in enumerate(label.split(" (")):
            text = line if k == 0 else "(" + line
            cv2.putText(canvas, text, (6, y + TILE // 2 + 16 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1,
                        cv2.LINE_AA)
        for j, img in enumerate(row):
            x = label_w + j * (TILE + 4)
            canvas[y:y + TILE, x:x + TILE] = _tile(img)
    write_png(path, canvas)
    return str(path)


def frames_figure(samples, plan, sim_frames: np.ndarray, path: Path, topic: str) -> str:
    """Real frames (crop box drawn), the policy's input view of them, and simulated frames."""
    import cv2

    n = max(1, min(6, len(samples)))
    real, views = [], []
    for orig, view, scale in samples[:n]:
        orig = np.ascontiguousarray(orig[..., :3]).copy()
        if plan is not None:
            x0, y0, x1, y1 = (int(round(v * scale)) for v in (plan.x0, plan.y0, plan.x1, plan.y1))
            cv2.rectangle(orig, (x0, y0), (x1, y1), (255, 220, 0), max(1, orig.shape[1] // 160))
        real.append(orig)
        views.append(view)
    return _grid([real, views, list(sim_frames[:n])],
                 ("real frame (crop)", "policy input (real)", "simulated (training DR)"),
                 f"{topic}: real frames beside simulated ones", path)


def grad_cam(module, images: torch.Tensor, state: torch.Tensor, priv: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """Grad-CAM at the encoder's last feature maps, for the actor (translation magnitude) and the critic (value)."""
    with torch.enable_grad(), torch.jit.optimized_execution(False):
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


def overlay(img: np.ndarray, cam: np.ndarray) -> np.ndarray:
    """A Grad-CAM map (0-1) over its image, half and half."""
    import cv2

    heat = cv2.applyColorMap((np.clip(cam, 0, 1) * 255).astype(np.uint8), cv2.COLORMAP_JET)[..., ::-1]
    return (0.5 * img[..., :3] + 0.5 * heat).astype(np.uint8)


def cam_figure(module, views: list, state: torch.Tensor, priv_mean: np.ndarray, path: Path, topic: str) -> str:
    imgs = torch.from_numpy(np.stack(views)) if views else torch.zeros((1, 64, 64, 3), dtype=torch.uint8)
    st = state.expand(len(imgs), -1)
    pr = torch.as_tensor(priv_mean, dtype=torch.float32).expand(len(imgs), -1)
    ca, cc = grad_cam(module, imgs, st, pr)

    rows = [[], [], []]
    for j in range(len(imgs)):
        img = imgs[j].numpy()
        rows[0].append(img)
        rows[1].append(overlay(img, ca[j]))
        rows[2].append(overlay(img, cc[j]))
    return _grid(rows, ("policy input", "actor Grad-CAM", "critic Grad-CAM (priv. at sim mean)"),
                 f"{topic}: where the networks look", path)


def ood_figure(t: np.ndarray, ood: np.ndarray, path: Path, topic: str) -> str:
    from s2r.io import write_png

    from .plot import COLORS, Panel, canvas, legend, text

    img = canvas(760, 260)
    text(img, f"{topic}: per-frame out-of-distribution score", (10, 18), 0.45)
    p = Panel(img, 60, 40, 680, 185, (t.min(), t.max()) if len(t) else (0, 1), (0.0, max(1.2, float(ood.max()) * 1.05)))
    p.line([p.xlim[0], p.xlim[1]], [1.0, 1.0], (214, 39, 40), dashed=False)
    p.line(t, ood, COLORS[0])
    text(img, "time (s)", (380, 252), 0.38)
    legend(img, [("OOD score", COLORS[0]), ("1 = the 99th percentile of sim frames", (214, 39, 40))], 70, 56)
    write_png(path, img)
    return str(path)


def actions_figure(t: np.ndarray, real: np.ndarray, sim: np.ndarray, names: list[str], path: Path, topic: str) -> str:
    """Per action dimension: the normalized action over time, and its distribution on real vs simulated frames."""
    from s2r.io import write_png

    from .plot import COLORS, Panel, canvas, legend, text

    d, pw, gap = real.shape[1], 150, 56
    img = canvas(60 + d * (pw + gap), 400)
    text(img, f"{topic}: policy actions on real frames vs on simulated frames (normalized)", (10, 18), 0.45)
    bins = np.linspace(-1, 1, 21)
    xlim = (t.min(), t.max()) if len(t) else (0, 1)
    for i in range(d):
        x = 50 + i * (pw + gap)
        Panel(img, x, 45, pw, 130, xlim, (-1.0, 1.0), names[i]).line(t, np.clip(real[:, i], -1, 1), COLORS[0])
        hs = [np.histogram(np.clip(v, -1, 1), bins=bins, density=True)[0] for v in (sim[:, i], real[:, i])]
        hp = Panel(img, x, 215, pw, 130, (-1.0, 1.0), (0.0, max(float(np.max(hs)), 1e-6) * 1.05))
        hp.bars(bins, hs[0], COLORS[0])
        hp.bars(bins, hs[1], COLORS[1])
    text(img, "over time (s)", (10, 192), 0.38)
    text(img, "distribution", (10, 362), 0.38)
    legend(img, [("sim", COLORS[0]), ("real", COLORS[1])], 10, 380)
    write_png(path, img)
    return str(path)


def _num(x, digits: int) -> str:
    """A report number, or "n/a" where it is undefined (null in report.json, the reason beside it)."""
    return "n/a" if x is None else f"{x:.{digits}f}"


def markdown_report(report: dict) -> str:
    lines = ["# s2r replay report", "", f"Policy: `{report['policy']}` (sha256 `{report['policy_sha256'][:12]}...`)",
             f"Frames: {report['frames']} in {report['seconds']:.1f} s"
             + (f" ({report['frames_per_s']:.0f} frames/s)" if report.get("frames_per_s") else ""), "",
             "How to read it: **Fréchet** and **KID** compare the policy encoder's features on these frames with "
             "those on simulated frames under the training randomization (0 = indistinguishable; the sim-vs-sim "
             "baseline shows the noise floor). An **OOD score** above 1 means a frame lies further from the "
             "simulated frames than 99% of them do. **Action W1** is how far the actions on real frames are "
             "distributed from those on simulated frames, in sim standard deviations. **TTA misses** is how often the "
             "policy's action moves by more than 1 cm (or its gripper decision flips) when the frame is given a "
             "little pixel noise or a dimmer exposure: a look it reads near the edge of what it knows. **Virtual "
             "grasps**: where the log has the commanded actions and the robot's joint states, each episode driven "
             "again by the policy on the frames warped to where it would have gone, and the share of its grasps "
             "within the pads' tolerance of the logged one (it orders looks; it is no success rate). **Camera "
             "re-aim**: the shift (pixels right, down) of the whole frame that best explains the policy's "
             "disagreement with the logged commands: a camera off its calibration shows as a shift of 8 pixels or "
             "more at 64.", ""]
    for e in report.get("errors", []):
        lines += [f"- **{e['file']}**: {e['error']}"]
    for f in report["files"]:
        lines += ["", f"## {f['file']}", ""]
        if f.get("truncated"):
            lines += [f"**Truncated**: read up to the cut ({f.get('truncation')}).", ""]
        lines += ["| topic | encoding | frames | failed | Fréchet (sim baseline) | KID | OOD mean / >1 | action W1 | "
                  "TTA misses | virtual grasps | camera re-aim |", "|---|---|---|---|---|---|---|---|---|---|---|"]
        for t in f["topics"]:
            g = t.get("gap")
            if g:
                lines.append(f"| `{t['topic']}` | {t['encoding']} | {t['frames']} | {t['failed_frames']} | "
                             f"{_num(g['frechet'], 2)} ({_num(g['frechet_sim_baseline'], 2)}) | {_num(g['kid'], 4)} | "
                             f"{g['ood']['mean']:.2f} / {g['ood']['fraction_over_1']:.0%} | "
                             f"{g['actions']['mean_w1_over_sim_std']:.2f} | "
                             f"{_pct((g.get('tta') or {}).get('miss_fraction'))} | {_virtual(g.get('virtual_loop'))} | "
                             f"{_shift(g.get('reaim'))} |")
            else:
                why = t.get("error") or (t.get("depth") or {}).get("note", "")
                lines.append(f"| `{t['topic']}` | {t['encoding']} | {t['frames']} | {t['failed_frames']} | {why} "
                             "| | | | | | |")
        for t in f["topics"]:
            pred = t.get("prediction") or {}
            if pred.get("predicted_success") is not None:
                lo, hi = pred["interval95"]
                lines += ["", f"`{t['topic']}`: **predicted success {pred['predicted_success']:.0%}** (95% interval "
                          f"{lo:.0%}-{hi:.0%}) from {pred['metric']} {pred['gap']:.4g} (the bundle's calibration.json)"
                          + _validation_text(pred.get("validation"))]
                if pred.get("caution"):
                    lines += ["", f"Caution: {pred['caution']}."]
            elif pred.get("note"):
                lines += ["", f"`{t['topic']}`: no predicted success: {pred['note']}"]
        lines += [_mount_line(t, report["policy"]) for t in f["topics"] if (t.get("camera_mount") or {}).get("tilt_rad")]
        for t in f["topics"]:
            if t.get("figures"):
                lines += ["", f"### `{t['topic']}`", "", f"Crop: {t['crop']['note']}", ""]
                lines += [f"![{k}]({v})" for k, v in t["figures"].items()]
    return "\n".join(lines) + "\n"


def _virtual(v: dict | None) -> str:
    if not v:
        return "-"
    if v.get("score") is None:
        return v.get("note", "-")
    return f"{v['success']:.0%} of {v['episodes']}"


def _mount_line(t: dict, policy: str) -> str:
    m = t["camera_mount"]
    rx, ry = m["tilt_rad"]
    across, flag = "", ""
    if m.get("across_view_m"):
        dx, dy = m["across_view_m"]
        across = f", and {dx * 1000:+.1f} / {dy * 1000:+.1f} mm across it (the dice of {m['sightings']} sightings)"
        flag = f" --camera-across {dx:.4f} {dy:.4f}"
    se = (m.get("uncertainty") or {}).get("se") or []
    if len(se) == 5 and None not in se[:3]:
        # the across errors go with the across reading only
        flag += " --camera-mount-se " + " ".join(f"{v:.4f}" for v in (se if across and None not in se else se[:3]))
    return (f"\n`{t['topic']}`: the camera's mount reads as turned {rx:+.3f} / {ry:+.3f} rad about its optical x / y "
            f"axes and moved {m['along_view_m'] * 1000:+.1f} mm along its view{across} from its calibration (the "
            f"table plane in {m['frames']} depth frames{_se_text(m)}). The closed loop of this policy with its camera "
            f"so mounted in simulation: `s2r eval --policy {policy} --camera-mount {rx:.4f} {ry:.4f} "
            f"{m['along_view_m']:.4f}{flag} --out eval.json`{_outside_text(m)}")


def _outside_text(m: dict) -> str:
    off = m.get("outside_training")
    if not off:
        return ""
    return (f". It lies outside the offsets this policy was trained on ({', '.join(off)}): there the offline score "
            "misjudges the closed loop and this command predicts it (README, \"Will my policy transfer?\")")


def _se_text(m: dict) -> str:
    u = m.get("uncertainty") or {}
    se = u.get("se") or []
    if len(se) < 3 or None in se[:3]:
        return ""
    text = f"; over {u['episodes_read']} episodes, standard errors {se[0]:.3f} / {se[1]:.3f} rad, {se[2] * 1000:.1f} mm"
    return text + (f", {se[3] * 1000:.1f} / {se[4] * 1000:.1f} mm across" if None not in se else "")


def _shift(r: dict | None) -> str:
    if not r or r.get("shift_px") is None:
        return "-"
    du, dv = r["shift_px"]
    return f"{du:+d}, {dv:+d} px"


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{x:.0%}"


def _validation_text(v: dict | None) -> str:
    """How the calibration that made a prediction fared on its own transfer table, as a clause."""
    if not v:
        return ""
    held = f"the held-out looks predicted within 10 points on {v['lodo_within_10']} of {v['lodo_pairs']}"
    if "domains" in v:
        rho = "no order to rank" if v["spearman"] is None else f"Spearman rho {v['spearman']:.2f}"
        return f"; on its {v['domains']} calibration domains: {rho}, {held}"
    return f"; the pooled line over {v['policies']} policies: Pearson r {v['pearson']:.2f}, {held}"
