"""How well can any critic fit the returns? Regress the demos' discounted returns from the cloned encoder's
features + state + privileged state, from state + privileged state, and from privileged state alone; train on the
first 80% of the demos, report the explained variance there and on the last 20% (other episodes).

    python scripts/critic_ceiling.py RUN_DIR      # a run with demos.npz (mc_return) and checkpoints/bc.pt
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from s2r.checkpoint import load_checkpoint, load_weights  # noqa: E402
from s2r.models import ModelConfig, build_agent, image_input, mlp  # noqa: E402
from s2r.train.losses import explained_variance  # noqa: E402


def fit(X, R, tr, te, name: str, epochs: int = 30) -> None:
    torch.manual_seed(0)
    net = mlp(X.shape[1], 256, 1)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    Xtr, Ytr = X[tr], R[tr]
    for ep in range(epochs):
        perm = torch.randperm(len(Ytr))
        for s in range(0, len(Ytr) - 255, 256):
            i = perm[s:s + 256]
            loss = 0.5 * (net(Xtr[i]).squeeze(-1) - Ytr[i]).pow(2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        if ep + 1 in (5, 15, epochs):
            with torch.no_grad():
                print(f"{name:<18} epoch {ep + 1:>2}: explained variance train "
                      f"{explained_variance(Ytr, net(Xtr).squeeze(-1)):.3f}, held-out "
                      f"{explained_variance(R[te], net(X[te]).squeeze(-1)):.3f}", flush=True)


def main(run: Path) -> None:
    torch.set_num_threads(1)
    with np.load(run / "demos.npz") as z:
        d = {k: torch.as_tensor(z[k]) for k in z.files}
    agent = build_agent(ModelConfig(), 64, False)
    load_weights(agent, load_checkpoint(run / "checkpoints" / "bc.pt")["model"])
    n = len(d["state"])
    keep = torch.isfinite(d["mc_return"])
    with torch.no_grad():
        F = torch.cat([agent.features(image_input({"rgb": d["rgb"][i:i + 512]})) for i in range(0, n, 512)])
    S, P, R = d["state"], d["priv"], d["mc_return"]
    tr = (torch.arange(n) < int(0.8 * n)) & keep
    te = (torch.arange(n) >= int(0.8 * n)) & keep
    print(f"{n} demo states ({int(tr.sum())} train, {int(te.sum())} held out); return variance {R[keep].var():.4f}")
    fit(torch.cat([F, S, P], 1), R, tr, te, "features+state+priv")
    fit(torch.cat([S, P], 1), R, tr, te, "state+priv")
    fit(P, R, tr, te, "priv")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
