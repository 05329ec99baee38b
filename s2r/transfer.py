"""``s2r transfer``: does the offline gap score predict closed-loop success? Measured on held-out domains.

For every domain, one log of expert-driven episodes on fixed seeds (``s2r record``: the same frames for every
policy, like a log a person would drive on the robot). For every (policy, domain) pair:

    gap      s2r replay of that log through the policy's bundle -- the reader, decoder and adapter a real log
             takes -- giving the Frechet distance, KID, OOD score, action gap and open-loop error
    success  s2r eval of the bundle in that domain, N seeded episodes (the first one filmed)

Each pair is written to ``pairs/`` as it ends, so a killed run resumes pair by pair. ``transfer.json`` holds the
table and, per gap metric, Pearson r (pooled), Spearman rho (within each policy) and MMRV (SimplerEnv's, pooled),
with the headline metric chosen by leave-one-domain-out (s2r.gap.calibration); ``transfer.png`` the scatter.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from s2r.config import SEEDS, EnvConfig
from s2r.errors import UserError
from s2r.io import write_json


@dataclass
class TransferConfig:
    """Closed-loop success and offline gap of policies x held-out domains, and how well the gap predicts success."""

    policies: list[Path]
    """exported bundles (s2r export)"""
    domains: list[str]
    """domain names (docs/domains.md), profile names or domain files"""
    out: Path
    episodes: int = 100
    """closed-loop episodes per (policy, domain); a finished pair with fewer is topped up (only the seeds after
    its own run), one with more keeps them"""
    seed: int = SEEDS.test.start
    """closed-loop episode k runs on seed + k"""
    log_episodes: int = 8
    """expert-driven episodes in each domain's gap log"""
    log_seed: int = SEEDS.gap_log.start
    log_size: Optional[int] = None
    """pixels of the gap logs' frames (default: the policies' own image size). A domain's sensor effects (noise,
    blur, JPEG, the path tracer's 2-sample noise) are drawn in the rendered image's pixels, so a 256-pixel log that
    replay shrinks 4x to the policy's 64 shows a quarter of the blur and of the noise the closed loop runs in"""
    num_envs: int = 2
    video: bool = True
    """film each pair's first episode (videos/POLICY__DOMAIN/)"""
    torch_threads: int = 2
    ray: Optional[str] = None
    """run each pair's closed-loop episodes on Ray (`s2r eval --ray`: local, auto or HOST:PORT); no videos then"""
    reaim: bool = False
    """also re-aim each pair's replay (s2r replay's camera re-aim, the ``reaimed_*`` metrics): about 26 s more a
    600-frame log on a 2-core machine (docs/decisions.md, 2026-12-24); on with ``--headline
    reaimed_phase_mix_per_policy``, which needs it. A finished pair replayed without it is replayed again"""
    calibrate: bool = True
    """fit each bundle's success-from-gap calibration and write it beside the bundle (calibration.json), where
    `s2r replay` reads it to report predicted_success"""
    matched_camera: bool = False
    """also read each domain's wrist-camera mount from a depth log (``mount_episodes`` expert episodes on the gap
    log's first seeds, s2r record --depth, read by s2r replay); where it lies outside ``mount_profile``'s camera
    ranges, run every policy closed loop in ``mount_profile`` with the camera so mounted (the matched camera) and add
    the composite verdict (s2r.gap.composite): those looks predicted by the matched camera, the rest by the headline"""
    mount_profile: str = "full"
    """whose camera ranges flag a look, and whose world the matched camera runs in"""
    mount_episodes: int = 10
    """expert episodes in each domain's depth log (the mount's reading; 10 read every look within 0.005 rad and
    1 mm of its centre, docs/decisions.md 2026-12-24)"""
    headline: Optional[str] = None
    """a headline metric fixed in advance (one of s2r.gap.calibration.METRICS, chosen on earlier tables): every
    leave-one-domain-out fold calibrates it instead of choosing one, so the verdict tests that choice on new
    policies or domains; or ``phase_mix_per_policy`` (s2r.gap.calibration.PER_POLICY): the graded misses with the
    approach's share chosen per policy, fold by fold, and each bundle calibrated on its own share; or
    ``phase_mix_virtual_blend`` (s2r.gap.calibration.BLEND): that share's mix averaged with the virtual loop within
    each policy; or ``reaimed_phase_mix_per_policy`` (s2r.gap.calibration.REAIMED): the per-policy mix of the
    replay's camera re-aim (its frames moved as a whole by the offset that best explains the policy's errors).
    Default: chosen fold by fold on this table"""


def _names(policies: list[Path]) -> list[str]:
    """A short unique name per bundle: its folder's name (its parent's too when two folders share a name)."""
    names = [p.name for p in policies]
    if len(set(names)) < len(names):
        names = [f"{p.parent.name}_{p.name}" for p in policies]
    if len(set(names)) < len(names):
        names = [f"{i}_{n}" for i, n in enumerate(names)]
    return [re.sub(r"[^A-Za-z0-9_.-]", "_", n) for n in names]


def _domain_name(domain: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", Path(domain).stem if domain.endswith((".yaml", ".yml", ".json")) else domain)


SHIPPED = Path(__file__).resolve().parent / "pretrained"
"""the bundles the package ships (s2r/pretrained): never calibrated in place by a transfer run"""


def _check(cfg: TransferConfig) -> None:
    from s2r.deploy.bundle import BundleError, check_bundle_files
    from s2r.gap.calibration import check_headline
    from s2r.randomizers import ProfileError, load_profile

    if cfg.ray:
        from s2r.deploy.fleet import check_ray

        check_ray()
    if not cfg.policies or not cfg.domains:
        raise UserError("give at least one --policies BUNDLE and one --domains DOMAIN")
    if cfg.episodes < 1 or cfg.log_episodes < 1:
        raise UserError("--episodes and --log-episodes must be at least 1")
    try:
        check_headline(cfg.headline)
    except ValueError as e:
        raise UserError(f"--headline: {e}") from None
    for p in cfg.policies:
        try:
            check_bundle_files(Path(p))
        except BundleError as e:
            raise UserError(str(e)) from None
        if cfg.calibrate and SHIPPED in Path(p).resolve().parents:
            raise UserError(f"{p}: a bundle shipped inside the s2r package, whose calibration.json this run would "
                            f"overwrite (it is refitted with scripts/recalibrate.py): copy it (cp -r {p} DIR) and "
                            "pass the copy, or add --no-calibrate")
    if cfg.matched_camera and cfg.mount_episodes < 1:
        raise UserError("--mount-episodes must be at least 1")
    for d in [*cfg.domains, *([cfg.mount_profile] if cfg.matched_camera else [])]:
        try:
            load_profile(d)
        except (ProfileError, ValueError) as e:
            raise UserError(f"--domains {d}: {e}") from None


def log_size(cfg: TransferConfig) -> int:
    """The gap logs' frame size: --log-size, else the largest image any of the policies takes."""
    if cfg.log_size is not None:
        return cfg.log_size
    from s2r.deploy.bundle import check_bundle_files

    return max(check_bundle_files(Path(p))["observation"]["image"]["height"] for p in cfg.policies)


def gap_log(cfg: TransferConfig, domain: str, size: int) -> Path:
    """The domain's expert-driven log at ``size`` pixels (written once, then reused by every policy and every
    resumed run; the size is in the name, so a log of another size is never taken for it)."""
    from s2r.record import RecordConfig
    from s2r.record import run as record

    log = Path(cfg.out) / "logs" / f"{_domain_name(domain)}_{size}px.mcap"
    if not log.exists():
        record(RecordConfig(out=log, episodes=cfg.log_episodes, seed=cfg.log_seed, log_size=size,
                            env=EnvConfig(profile=domain), torch_threads=cfg.torch_threads))
    return log


def _unaimed(gap: dict) -> bool:
    """Whether a pair's gap was replayed without the camera re-aim (its re-aimed components all None)."""
    from s2r.gap.calibration import REAIMED_KEYS, REAIMED_PREFIX

    return all(gap.get(REAIMED_PREFIX + m) is None for m in REAIMED_KEYS)


def gap_metrics(report: dict) -> dict:
    """The gap numbers of a one-topic replay report, by metric name (None where the report has none)."""
    from s2r.gap.calibration import gap_values

    return gap_values(report["files"][0]["topics"][0]["gap"])


def run_pair(cfg: TransferConfig, policy: Path, pname: str, domain: str, log: Path, size: int) -> dict:
    """One (policy, domain): its gap through s2r replay and its success through s2r eval; written to pairs/."""
    from s2r.deploy.replay import ReplayConfig
    from s2r.deploy.replay import run as replay
    from s2r.evaluate import EvalConfig, merge_runs, report
    from s2r.evaluate import run as evaluate
    from s2r.gap.calibration import REAIMED, gap_values

    dname = _domain_name(domain)
    out = Path(cfg.out)
    path = out / "pairs" / f"{pname}__{dname}.json"
    old = json.loads(path.read_text()) if path.exists() else None
    if old is not None and old["episodes"] < cfg.episodes:
        old = _top_up(cfg, Path(policy), old, path, out / "eval" / f"{pname}__{dname}.json")
    reaim = cfg.reaim or cfg.headline == REAIMED
    if old is not None and not set(gap_values({})) - set(old["gap"]) and not (reaim and _unaimed(old["gap"])):
        return old
    rep_dir = out / "replay" / f"{pname}__{dname}"
    replay(ReplayConfig(policy=Path(policy), mcap=log, out=rep_dir, figures=False, copy_camera=False,
                        torch_threads=cfg.torch_threads, reaim=reaim))
    gap = gap_metrics(json.loads((rep_dir / "report.json").read_text()))
    if old is not None:  # a pair from before a gap metric was added: its replay again, its closed loop kept
        pair = dict(old, gap=gap)
        write_json(path, pair)
        return pair
    ev_path = out / "eval" / f"{pname}__{dname}.json"
    evaluate(EvalConfig(out=ev_path, policy=Path(policy), episodes=cfg.episodes, seed=cfg.seed, profile=domain,
                        num_envs=cfg.num_envs, torch_threads=cfg.torch_threads, video_episodes=1, ray=cfg.ray,
                        video=out / "videos" / f"{pname}__{dname}" if cfg.video and not cfg.ray else None))
    pair = dict(policy=pname, bundle=str(policy), domain=dname, domain_source=domain, gap=gap, seed=cfg.seed,
                log=str(log), log_episodes=cfg.log_episodes, log_size=size, **_success(json.loads(ev_path.read_text())))
    write_json(path, pair)
    return pair


def _success(ev: dict) -> dict:
    return dict(success_rate=ev["success_rate"], successes=int(sum(ev["successes"])), episodes=ev["episodes"],
                success_ci95=ev["success_ci95"])


def _top_up(cfg: TransferConfig, policy: Path, old: dict, path: Path, ev_path: Path) -> dict:
    """A finished pair asked for more episodes than it has: only the seeds after its last run, merged into its
    evaluation (episode k is seed + k whatever the batch, so the merged one is the evaluation of them all)."""
    from s2r.evaluate import EvalConfig, merge_runs, report
    from s2r.evaluate import run as evaluate

    if old["seed"] != cfg.seed:
        raise UserError(f"{path}: its episodes start at seed {old['seed']}, not --seed {cfg.seed}: "
                        "top it up with its own seed or use another --out")
    ev = json.loads(ev_path.read_text())
    if ev["episodes"] < cfg.episodes:  # (else a run killed after the merge, before the pair was written)
        more = ev_path.with_name(f"{ev_path.stem}__from_{cfg.seed + ev['episodes']}.json")
        evaluate(EvalConfig(out=more, policy=policy, episodes=cfg.episodes - ev["episodes"],
                            seed=cfg.seed + ev["episodes"], profile=old["domain_source"], num_envs=cfg.num_envs,
                            torch_threads=cfg.torch_threads, ray=cfg.ray))
        ev = report(merge_runs([ev, json.loads(more.read_text())]), ev["source"], ev["profile"], ev["seed"])
        write_json(ev_path, ev)
        more.unlink()
    pair = dict(old, **_success(ev))
    write_json(path, pair)
    return pair


def run(cfg: TransferConfig) -> dict:
    import torch

    from s2r.gap.calibration import summarize
    from s2r.progress import tqdm

    _check(cfg)
    torch.set_num_threads(cfg.torch_threads)
    out = Path(cfg.out)
    names = _names([Path(p) for p in cfg.policies])
    pairs = []
    todo = [(p, n, d) for d in cfg.domains for p, n in zip(cfg.policies, names)]
    size = log_size(cfg)
    bar = tqdm(todo, desc="transfer", unit="pair")
    for policy, pname, domain in bar:
        bar.set_postfix(policy=pname, domain=_domain_name(domain))
        pairs.append(run_pair(cfg, Path(policy), pname, domain, gap_log(cfg, domain, size), size))
    result = summarize(pairs, headline=cfg.headline)
    result.update(config=dict(episodes=cfg.episodes, seed=cfg.seed, log_episodes=cfg.log_episodes,
                              log_seed=cfg.log_seed, log_size=size, domains=list(cfg.domains),
                              policies=[str(p) for p in cfg.policies], headline=cfg.headline))
    if cfg.matched_camera:
        result["composite"] = matched_composite(cfg, pairs, result, size)
    write_json(out / "transfer.json", result)
    plot_pairs(pairs, result, out / "transfer.png")
    if cfg.calibrate:
        _write_calibrations(cfg, names, result)
    print(_table(pairs, result))
    return dict(out=str(out / "transfer.json"), pairs=len(pairs), headline=result["headline"]["metric"],
                pearson=result["headline"].get("pearson"), mmrv=result["headline"].get("mmrv"),
                mmrv_pooled=result["headline"].get("mmrv_pooled"))


def mount_flag(cfg: TransferConfig, domain: str, size: int) -> dict:
    """A domain's camera mount as `s2r replay` reads it from a depth log of its first expert episodes, and which of
    its numbers lie outside ``mount_profile``'s camera ranges (kept in mount/DOMAIN.json: read once)."""
    from s2r.deploy.mount import outside_training, reading, training_bounds
    from s2r.deploy.replay import ReplayConfig
    from s2r.deploy.replay import run as replay
    from s2r.export import camera_mount_json
    from s2r.record import DEPTH_TOPIC, RecordConfig
    from s2r.record import run as record

    out, dname = Path(cfg.out) / "mount", _domain_name(domain)
    path = out / f"{dname}.json"
    if path.exists():
        return json.loads(path.read_text())
    log = Path(cfg.out) / "logs" / f"{dname}_{size}px_depth{cfg.mount_episodes}.mcap"
    if not log.exists():
        record(RecordConfig(out=log, episodes=cfg.mount_episodes, seed=cfg.log_seed, log_size=size, depth=True,
                            env=EnvConfig(profile=domain), torch_threads=cfg.torch_threads))
    replay(ReplayConfig(policy=Path(cfg.policies[0]), mcap=log, out=out / dname, figures=False, copy_camera=False,
                        tta=False, virtual_loop=False, reaim=False, torch_threads=cfg.torch_threads))
    topics = json.loads((out / dname / "report.json").read_text())["files"][0]["topics"]
    m = next(t for t in topics if t["topic"] == DEPTH_TOPIC)["camera_mount"]
    read = reading(m)
    bounds = training_bounds(camera_mount_json(EnvConfig(profile=cfg.mount_profile)))
    flag = dict(domain=dname, reading=read, note=m.get("note"), outside=outside_training(read, bounds) if read else [])
    write_json(path, flag)
    return flag


def matched_success(cfg: TransferConfig, pair: dict, reading: list) -> float:
    """The pair's policy closed loop in ``mount_profile`` with the camera mounted at ``reading`` (the pair's episode
    count and seeds; kept in matched/POLICY__DOMAIN.json)."""
    from s2r.evaluate import EvalConfig
    from s2r.evaluate import run as evaluate

    path = Path(cfg.out) / "matched" / f"{pair['policy']}__{pair['domain']}.json"
    if not path.exists():
        evaluate(EvalConfig(out=path, policy=Path(pair["bundle"]), episodes=cfg.episodes, seed=cfg.seed,
                            profile=cfg.mount_profile, camera_mount=tuple(reading[:3]),
                            camera_across=None if None in reading[3:5] else tuple(reading[3:5]),
                            num_envs=cfg.num_envs, torch_threads=cfg.torch_threads, ray=cfg.ray))
    return json.loads(path.read_text())["success_rate"]


def matched_composite(cfg: TransferConfig, pairs: list[dict], result: dict, size: int) -> dict:
    """The composite verdict (s2r.gap.composite) of this table: its flagged looks by the matched camera."""
    from s2r.gap.composite import composite

    flags = {_domain_name(d): mount_flag(cfg, d, size) for d in cfg.domains}
    matched = {(p["policy"], p["domain"]): matched_success(cfg, p, flags[p["domain"]]["reading"])
               for p in pairs if flags[p["domain"]]["outside"]}
    comp = composite(result["pairs"], result["lodo_predictions"], matched, result["headline"]["metric"])
    return dict(comp, mount_profile=cfg.mount_profile, readings=flags)


def _write_calibrations(cfg: TransferConfig, names: list[str], result: dict) -> None:
    for policy, name in zip(cfg.policies, names):
        cal, path = result["calibrations"].get(name), Path(policy) / "calibration.json"
        if cal is not None:
            write_json(path, cal)
        elif path.exists():  # said, not removed: it is the verdict of the table it was fitted on
            print(f"{name}: too few usable pairs here for a calibration; {path} is an earlier table's, left as it was")


def _table(pairs: list[dict], result: dict) -> str:
    m = result["headline"]["metric"]
    lines = [f"{'policy':<24} {'domain':<18} {'success':>8} {m:>16}"]
    for p in pairs:
        v = p["gap"].get(m)
        lines.append(f"{p['policy']:<24} {p['domain']:<18} {p['success_rate']:>8.2f} "
                     f"{'-' if v is None else format(v, '.4g'):>16}")
    return "\n".join(lines + verdict_lines(result)[:2])


def _fmt(x: float | None, spec: str) -> str:
    return "n/a" if x is None else format(x, spec)


def verdict_lines(result: dict) -> list[str]:
    """transfer.json's verdict as the benchmark prints it: the headline's figures, then one line per metric."""
    from s2r.gap.calibration import RANKS_RHO

    h = result["headline"]
    fixed = " (fixed in advance)" if h.get("fixed_in_advance") else ""
    if h.get("mix_per_policy"):  # the PER_POLICY headline: each policy's approach share
        fixed += f" with the approach's share k/7 per policy {h['mix_per_policy']}"
    lines = [f"{len(result['pairs'])} pairs; headline {h['metric']}{fixed}: Pearson r {h['pearson']}, Spearman within "
             f"{h['spearman_within']}, MMRV {h['mmrv']} per domain (SimplerEnv's) / {h['mmrv_pooled']} pooled, "
             f"leave-one-domain-out within 10 points {h['lodo_within_10']} ({h.get('lodo_refused')} refused as "
             f"outside the calibrated range; {h.get('lodo_within_10_of_predicted')} of the predictions made; a "
             f"perfect score would reach {h.get('lodo_within_10_ceiling')} at these episode counts; each policy's "
             f"mean over its other domains, with no gap, {h.get('lodo_within_10_no_gap')})",
             f"  the held-out predictions' Spearman rho with the measured successes, within each policy (+1 at best; "
             f"harsher than the headline's own order): {h.get('lodo_rank_within')}",
             f"  a perfect score would meet the rank bar (rho <= {RANKS_RHO}) within every policy with an order at "
             f"once in {_fmt(h.get('rank_bar_ceiling'), '.0%')} of re-measurements at these episode counts"]
    for pol, c in result.get("rank_ceilings", {}).items():
        lines.append(f"  rank ceiling {pol}: success sd {c['success_sd']:.3f} beside binomial noise {c['noise_sd']:.3f}"
                     f" (reliability {c['reliability']:.2f}); a perfect score's rho {c['median_rho']} in the median "
                     f"re-measurement, >= {-RANKS_RHO} in {c['reaches']:.0%}; within 10 points held out "
                     f"{_fmt(c.get('within_10'), '.0%')}")
    if result.get("composite"):
        c = result["composite"]
        lines.append(f"  composite (looks whose depth reads the camera outside {c['mount_profile']}'s mounts predicted "
                     f"by the matched camera: {c['flagged'] or 'none'}): Pearson r {c['pearson']}, Spearman within "
                     f"{c['spearman_within']}, MMRV {c['mmrv']}, within 10 points {c['lodo_within_10']}")
    for m, s in result["metrics"].items():
        lines.append(f"  {m:<16} Pearson {s['pearson']}, MMRV {s['mmrv']} / {s['mmrv_pooled']} pooled, Spearman "
                     f"within (worst) {s['spearman_within_max']}")
    return lines


def plot_pairs(pairs: list[dict], result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from s2r.io import savefig

    m = result["headline"]["metric"]
    policies = sorted({p["policy"] for p in pairs})
    domains = sorted({p["domain"] for p in pairs})
    markers = "osD^v<>ph*XPd8Hx+1234"  # 21 shapes, the filled first: 18 domains (two sets) without a repeat
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for i, pol in enumerate(policies):
        for j, dom in enumerate(domains):
            pts = [p for p in pairs if p["policy"] == pol and p["domain"] == dom and p["gap"].get(m) is not None]
            for p in pts:
                ax.scatter(p["gap"][m], p["success_rate"], color=f"C{i % 10}", marker=markers[j % len(markers)],
                           s=40, label=f"{pol}" if j == 0 else None)
    for j, dom in enumerate(domains):
        ax.scatter([], [], color="grey", marker=markers[j % len(markers)], label=dom)
    h = result["headline"]
    ax.set_xlabel(f"{m} (gap of the domain's log, through s2r replay)")
    ax.set_ylabel("closed-loop success in the domain")
    ax.set_ylim(-0.03, 1.03)
    ax.set_title(f"gap vs success: Pearson r {_fmt(h.get('pearson'), '.2f')}, MMRV {_fmt(h.get('mmrv'), '.3f')}",
                 fontsize=10)
    ax.legend(fontsize=6, loc="best", ncol=2)
    savefig(fig, path)


__all__ = ["TransferConfig", "run", "verdict_lines"]
