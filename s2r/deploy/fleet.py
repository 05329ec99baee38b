"""Fleet replay on Ray: many logs, many machines, the same numbers as ``s2r replay``.

Each log is one task on a pool of Ray actors. An actor loads the bundle once and replays whole files with s2r's
own reader, decoder, adapter and replayer (``Replayer.run_file``): the reading, decoding and the policy's batches
stay on the machine that holds the file's bytes, and a damaged chunk is skipped and counted exactly as in one
process. Ray Data's ``read_mcap`` is not used: it reads through mcap's reader, which stops at the first damaged
chunk, and one failed read task fails the dataset (docs/scaling.md). A log that kills its actor is reported as
such; the other logs' results are kept.

The driver gathers the per-file reports in input order into the report.json, report.md and actions.csv the local
path writes, plus ``fleet.json`` / ``fleet.png``: per log its frames, failed frames, headline gap score and
predicted success. Each actor writes its logs' figures into the shared output folder, and their camera copies
and actions as ``replay_mcap/<log>.mcap``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

RAY_MISSING = "--ray needs Ray: pip install 's2r[ray]' (ray[data]==2.60.0), or drop --ray to replay in this process"


def check_ray() -> None:
    from s2r.errors import UserError

    try:
        import ray  # noqa: F401
    except ImportError:
        raise UserError(RAY_MISSING) from None


def connect(address: str, num_cpus: int | None = None) -> None:
    """``local``: a cluster in this process's machine; ``auto``: the running cluster, else a local one; anything
    else: a cluster's address (``HOST:PORT``)."""
    import ray

    from s2r.errors import UserError

    if ray.is_initialized():
        return
    kw = dict(log_to_driver=False, include_dashboard=False)
    if address == "local":
        ray.init(num_cpus=num_cpus, **kw)
        return
    try:
        ray.init(address="auto" if address == "auto" else address, **kw)
    except ConnectionError as e:
        if address != "auto":
            raise UserError(f"--ray {address}: no Ray cluster there ({str(e).splitlines()[0]}); start one with "
                            "`ray start --head` or use --ray local") from None
        ray.init(num_cpus=num_cpus, **kw)


class ReplayWorker:
    """One Ray actor: the bundle loaded once, whole logs replayed through s2r's own replayer."""

    def __init__(self, cfg):
        import torch

        from .bundle import load_policy
        from .replayer import Replayer

        self.cfg = cfg
        torch.set_num_threads(self.cfg.torch_threads)
        self.rp = Replayer(load_policy(self.cfg.policy), self.cfg)

    def ready(self) -> bool:
        return True

    def replay(self, path: str) -> dict:
        from .reader import LogError
        from .replayer import OutputLog

        out = Path(self.cfg.out)
        writer = OutputLog(out / "replay_mcap" / f"{Path(path).stem}.mcap") if self.cfg.copy_camera else None
        self.rp.csv_rows = []
        try:
            rep = self.rp.run_file(Path(path), out, writer)
        except LogError as e:
            if writer is not None:
                writer.close(keep=False)
            return dict(file=path, error=str(e))
        if writer is not None:
            writer.close(keep=True)
        return dict(file=path, report=rep, csv_rows=self.rp.csv_rows, cameras=writer.cameras if writer else {})


def replay_on_ray(cfg, files: list[Path]) -> tuple[list, list, list, dict, float]:
    """The logs over a pool of actors (one per CPU the cluster offers, at most one per log). Returns the per-file
    reports in input order, the errors, the actions.csv rows, the camera topics written and the seconds from the
    actors being ready (the bundle loaded in each; the cluster's and the actors' start-up excluded) to the end."""
    import time

    import ray
    from ray.util import ActorPool

    from s2r.progress import tqdm

    connect(cfg.ray, cfg.ray_cpus or None)
    (Path(cfg.out) / "replay_mcap").mkdir(parents=True, exist_ok=True)
    n = max(1, min(len(files), int(ray.cluster_resources().get("CPU", 1))))
    actor = ray.remote(num_cpus=1)(ReplayWorker)
    # one CPU per actor: the cluster's parallelism is the actors, not threads inside them
    one = dataclasses.replace(cfg, ray=None, decode_threads=1, torch_threads=1)
    actors = [actor.remote(one) for _ in range(n)]
    ray.get([a.ready.remote() for a in actors])
    t0 = time.time()
    pool = ActorPool(actors)
    results = {}
    bar = tqdm(total=len(files), desc="fleet replay", unit="log")
    for f in files:
        pool.submit(lambda a, p: a.replay.remote(p), str(f))
    while pool.has_next():
        try:
            r = pool.get_next_unordered()
        except ray.exceptions.RayError as e:  # the actor died with its log: name it, keep the others
            r = dict(file=None, error=f"replay worker failed: {type(e).__name__}")
        results[r["file"]] = r
        bar.update(1)
    bar.close()
    files_out, errors, rows, cameras = [], [], [], {}
    for f in files:
        r = results.get(str(f), dict(file=str(f), error="replay worker failed before reporting this log"))
        if "error" in r:
            errors.append(dict(file=str(f), error=r["error"]))
            continue
        files_out.append(r["report"])
        rows += r["csv_rows"]
        cameras.update(r["cameras"])
    return files_out, errors, rows, cameras, time.time() - t0


def fleet_summary(report: dict) -> dict:
    """fleet.json: per log its frames, failed frames, headline gap score and predicted success."""
    from s2r.gap.calibration import gap_values

    logs = []
    for f in report["files"]:
        for t in f["topics"]:
            gap = t.get("gap") or {}
            pred = t.get("prediction") or {}
            logs.append(dict(file=f["file"], topic=t["topic"], frames=t["frames"], failed_frames=t["failed_frames"],
                             skipped_chunks=len(f.get("skipped") or []), truncated=f.get("truncated"),
                             gap=gap_values(gap) if gap else None, prediction=pred.get("predicted_success"),
                             prediction_note=pred.get("note"), prediction_caution=pred.get("caution")))
    logs += [dict(file=e["file"], error=e["error"]) for e in report["errors"]]
    return dict(logs=logs, files=len(report["files"]), errors=len(report["errors"]), frames=report["frames"])


def fleet_figure(summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from s2r.io import savefig

    rows = [r for r in summary["logs"] if "error" not in r]
    labels = [f"{Path(r['file']).stem}\n{r['topic']}"[-40:] for r in rows]
    fig, axes = plt.subplots(1, 2, figsize=(9, 0.45 * len(rows) + 1.6), sharey=True)
    y = range(len(rows))
    axes[0].barh(y, [r["frames"] for r in rows], color="C0", label="frames")
    axes[0].barh(y, [r["failed_frames"] for r in rows], color="C3", label="failed")
    axes[0].set_yticks(list(y), labels, fontsize=6)
    axes[0].legend(fontsize=7)
    axes[0].set_xlabel("frames")
    axes[1].barh(y, [(r["gap"] or {}).get("frechet") or 0 for r in rows], color="C1")
    axes[1].set_xlabel("Frechet distance (policy features)")
    fig.suptitle(f"fleet replay: {summary['files']} logs, {summary['errors']} refused, {summary['frames']} frames",
                 fontsize=9)
    savefig(fig, path)
