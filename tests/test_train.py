"""The trainer: its maths against hand-computed values, and real short runs on the real simulator."""

import csv
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from conftest import ROOT, run_cli
from s2r.train.losses import clipped_surrogate, compute_gae

# --relabel: the aggregate set's files are part of what a resumed run must rebuild (the recipe runs without them)
TINY = ["--relabel", "--total-steps", "96", "--num-envs", "2", "--num-steps", "16", "--demo-episodes", "4",
        "--demo-chunk", "1", "--bc-epochs", "1", "--critic-warmup", "1", "--eval-episodes", "2", "--eval-every", "2",
        "--checkpoint-every", "1", "--no-tensorboard"]


def test_gae_against_hand_computed_values():
    rewards = torch.tensor([[1.0], [0.0], [2.0]])
    values = torch.tensor([[0.5], [0.4], [0.3]])
    dones = torch.tensor([[0.0], [0.0], [1.0]])  # obs[2] starts a new episode
    adv, ret = compute_gae(rewards, values, dones, torch.tensor([0.2]), torch.tensor([0.0]), gamma=0.9, lam=0.8)
    # t=2: 2 + .9*.2 - .3 = 1.88 ; t=1: episode ends, 0 - .4 = -.4 ; t=0: 1 + .9*.4 - .5 + .9*.8*(-.4) = .572
    assert adv[:, 0].tolist() == pytest.approx([0.572, -0.4, 1.88])
    assert ret[:, 0].tolist() == pytest.approx([1.072, 0.0, 2.18])


def test_clipped_objective_against_hand_computed_values():
    ratio = torch.tensor([0.5, 1.0, 1.5])
    adv = torch.tensor([1.0, -1.0, 1.0])
    # per sample max(-A r, -A clip(r, .8, 1.2)): -0.5, 1.0, -1.2
    assert clipped_surrogate(ratio, adv, 0.2).item() == pytest.approx((-0.5 + 1.0 - 1.2) / 3)
    assert clipped_surrogate(ratio, adv, 0.2, torch.tensor([1.0, 1.0, 0.0])).item() == pytest.approx(0.25)
    # dual clip: a negative advantage's loss stops at -3 A however far the ratio ran, and its gradient there is 0
    r = torch.tensor([1e6, 2.0], requires_grad=True)
    loss = clipped_surrogate(r, torch.tensor([-1.0, -1.0]), 0.2, dual_clip=3.0)
    assert loss.item() == pytest.approx((3.0 + 2.0) / 2)
    loss.backward()
    assert r.grad.tolist() == [0.0, 0.5]


def test_heading_frame_turns_the_actor_output_with_the_tcp_yaw():
    """The actor's position action is in the tcp's heading frame: at yaw 90 degrees its x is the root's y."""
    import math

    from transforms3d.euler import euler2quat

    from s2r.contract import STATE as STATE_LAYOUT
    from s2r.models import HeadingFrame

    i = STATE_LAYOUT.index("tcp_pose.qw")
    h = HeadingFrame(i)
    state = torch.zeros(2, len(STATE_LAYOUT))
    for k, yaw in enumerate((0.0, math.pi / 2)):  # tcp pointing down (x turned by pi), then turned about world z
        state[k, i:i + 4] = torch.tensor(euler2quat(math.pi, 0.0, yaw, "sxyz"), dtype=torch.float32)
    v = torch.tensor([[1.0, 0.0, 0.5, 0.3], [1.0, 0.0, 0.5, 0.3]])
    out = h.rotate(v, state)
    assert out[0].tolist() == pytest.approx([1.0, 0.0, 0.5, 0.3], abs=1e-6)
    assert out[1].tolist() == pytest.approx([0.0, 1.0, 0.5, 0.3], abs=1e-6)
    assert torch.allclose(h.rotate(out, state, inverse=True), v, atol=1e-6)
    assert HeadingFrame(-1).rotate(v, state).tolist() == v.tolist()  # off: identity


def test_keypoint_pooling_finds_a_peak():
    from s2r.models import Encoder

    enc = Encoder(pool="keypoints")
    maps = torch.zeros(1, 2, 8, 8)
    maps[0, 0, 1, 6] = 30.0  # row 1 (y near -1), column 6 (x near +1)
    maps[0, 1, 7, 0] = 30.0
    kp = enc.pool(maps)[0]
    c = maps.shape[1]
    xs, ys = kp[c:2 * c], kp[2 * c:]
    lin = torch.linspace(-1, 1, 8)
    assert xs.tolist() == pytest.approx([lin[6].item(), lin[0].item()], abs=1e-3)
    assert ys.tolist() == pytest.approx([lin[1].item(), lin[7].item()], abs=1e-3)


def test_behaviour_cloning_lowers_action_error_on_demos(tmp_path):
    from s2r.config import EnvConfig
    from s2r.envs.vector import make_vector_env, to_torch
    from s2r.models import build_agent, image_input
    from s2r.train.config import TrainConfig
    from s2r.train.losses import behaviour_clone, fit_critic
    from s2r.train.rollout import collect_demos

    cfg = TrainConfig(run_dir=tmp_path, bc_epochs=40, bc_batch_size=8, env=EnvConfig(profile="none"), aux_coef=0.0,
                      critic_pretrain_epochs=300)
    envs = make_vector_env(cfg.env, 1, asynchronous=False)
    d = collect_demos(envs, 6, 0, False)
    demos = to_torch(d, keys=tuple(d))
    agent = build_agent(cfg.model, cfg.env.image_size, cfg.env.use_depth)
    envs.close()
    torch.manual_seed(0)

    def mse():
        with torch.no_grad():
            return float(((agent(image_input(demos), demos["state"]) - demos["expert"].clamp(-1, 1)) ** 2).mean())

    before = mse()
    behaviour_clone(agent, demos, cfg)
    assert mse() < 0.7 * before
    # the critic's warm start on the demos' discounted returns (every episode of a 6-episode collection ended)
    assert torch.isfinite(demos["mc_return"]).all() and demos["mc_return"].max() >= 1.0  # success pays 1
    assert fit_critic(agent, demos, cfg) > 0.8


def test_discounted_returns_against_hand_computed_values():
    from s2r.train.rollout import discounted_returns

    # two workers; worker 0's episode ends at t=1, then a new one runs unfinished; worker 1's ends at t=2
    rewards = np.array([[1.0, 0.0], [2.0, 1.0], [3.0, 4.0]], np.float32)
    ends = np.array([[False, False], [True, False], [False, True]])
    g = discounted_returns(rewards, ends, 0.5)
    assert g[:, 1].tolist() == [0 + 0.5 * (1 + 0.5 * 4), 1 + 0.5 * 4, 4]
    assert g[:2, 0].tolist() == [1 + 0.5 * 2, 2] and np.isnan(g[2, 0])


def test_the_gates_pooled_explained_variance_is_that_of_the_batches_together():
    from s2r.train.losses import ev_moments, explained_variance, pooled_explained_variance

    # batch a: returns 0, 1 and values 0.5, 0.5; batch b: returns 2, 3 and values 2, 3 (exact)
    a = (torch.tensor([0.0, 1.0]), torch.tensor([0.5, 0.5]))
    b = (torch.tensor([2.0, 3.0]), torch.tensor([2.0, 3.0]))
    # together: y = 0, 1, 2, 3 (population variance 1.25), residuals -0.5, 0.5, 0, 0 (variance 0.125)
    pooled = pooled_explained_variance([ev_moments(*a), ev_moments(*b)])
    assert pooled == pytest.approx(1 - 0.125 / 1.25)
    # one batch alone: its own ratio (population form; explained_variance's unbiased ratio is the same)
    assert pooled_explained_variance([ev_moments(*a)]) == pytest.approx(explained_variance(*a)) == pytest.approx(0.0)
    assert np.isnan(pooled_explained_variance([])) and np.isnan(pooled_explained_variance([ev_moments(
        torch.ones(3), torch.zeros(3))]))


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """One tiny uninterrupted run (one CLI call); the kill test's resumed run must end as it did, which also
    shows that the same seed gives the same run in another process."""
    d = tmp_path_factory.mktemp("run")
    r = run_cli("train", "--run-dir", str(d), "--seed", "3", *TINY, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return d


def read_metrics(run_dir):
    with open(run_dir / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.heavy
def test_short_run_writes_checkpoints_metrics_and_config(tiny_run):
    d = tiny_run
    assert (d / "checkpoints" / "latest.pt").is_file() and (d / "checkpoints" / "best.pt").is_file()
    assert (d / "config.json").is_file() and (d / "demos.npz").is_file()
    rows = read_metrics(d)
    assert {"global_step", "wall_time", "sps", "success_rate", "episode_return"} <= set(rows[0])
    assert [int(r["global_step"]) for r in rows] == [0, 32, 64, 96]
    ck = torch.load(d / "checkpoints" / "latest.pt", weights_only=False)
    assert ck["global_step"] == 96 and ck["update"] == 3 and "optimizer" in ck and "rng" in ck
    # "model" is the moving average of the trained weights ("online"): near them, not equal after 3 updates
    diff = max(float((ck["model"][k] - ck["online"][k]).abs().max()) for k in ck["model"])
    assert 0 < diff < 0.05


@pytest.mark.heavy
def test_reused_demos_warm_start_the_critic_only_for_the_objective_their_returns_are_of(tiny_run):
    from s2r.config import EnvConfig
    from s2r.train.config import TrainConfig
    from s2r.train.warm_start import returns_for

    with np.load(tiny_run / "demos.npz") as z:
        saved = {k: z[k] for k in z.files}
    assert float(saved["returns_gamma"]) == 0.9 and str(saved["returns_reward_mode"]) == "normalized_dense"
    same = returns_for(dict(saved), TrainConfig(run_dir=tiny_run))
    assert "mc_return" in same and "returns_gamma" not in same and "returns_reward_mode" not in same
    for other in (TrainConfig(run_dir=tiny_run, gamma=0.99),
                  TrainConfig(run_dir=tiny_run, env=EnvConfig(reward_mode="sparse"))):
        kept = returns_for(dict(saved), other)
        assert "mc_return" not in kept and set(kept) == set(same) - {"mc_return"}
    old = {k: v for k, v in saved.items() if not k.startswith("returns_")}  # demos from before the record
    assert "mc_return" in returns_for(dict(old), TrainConfig(run_dir=tiny_run, gamma=0.99))


@pytest.mark.heavy
def test_a_run_with_adr_drives_the_profile_and_keeps_its_state(tmp_path):
    # every numeric range of `full` (the default), the JPEG quality (an integer) and the distractors' colours (a list
    # of RGB lists) among them: their boundary episodes must reach the axes in the shapes the axes sample
    # every end halfway out (no end gathers its 16 boundary episodes for a verdict in a run this short)
    r = run_cli("train", "--run-dir", str(tmp_path), "--seed", "3", *TINY, "--profile", "full", "--adr",
                "--adr-schedule.start-width", "0.5", timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    progress = [float(r["adr_progress"]) for r in read_metrics(tmp_path)[1:]]  # row 0: the clone's evaluation
    assert progress == pytest.approx([0.5] * 3)
    assert json.loads((tmp_path / "config.json").read_text())["adr_schedule"]["start_width"] == 0.5
    adr = torch.load(tmp_path / "checkpoints" / "latest.pt", weights_only=False)["adr"]
    assert {"camera.jpeg_quality", "object.distractor_rgb", "lighting.ambient"} <= set(adr["current"])


def test_train_refuses_bad_input_in_one_line(tmp_path):
    r = run_cli("train", "--run-dir", str(tmp_path / "r"), "--profile", "nosuch.yaml", "--total-steps", "10")
    assert r.returncode == 2 and "no such file" in r.stderr and "Traceback" not in r.stderr
    r = run_cli("train", "--run-dir", str(tmp_path / "r2"), "--resume")
    assert r.returncode == 2 and "holds no checkpoint" in r.stderr
    r = run_cli("train", "--run-dir", str(tmp_path / "r3"), "--bc-epochs", "-1")  # once, it started collecting
    assert r.returncode == 2 and "no negative epoch count" in r.stderr and not (tmp_path / "r3").exists()


WALL_CLOCK = {"wall_time", "sps", "rollout_sps", "eval_time"}
STRICT = {"global_step", "update", "success_rate", "episode_return", "episode_length", "episodes", "eval_success_rate",
          "policy_loss", "value_loss", "bc_loss", "entropy", "pg_weight", "surrogate_share", "bc_coef", "learning_rate"}
EXACT = {"global_step", "update", "episodes", "pg_weight", "critic_warmup"}


def _run_until(args, log, until, what):
    """Start ``s2r train`` and kill -9 its whole process group (learner and workers) once ``until()`` holds."""
    with open(log, "a") as out:
        p = subprocess.Popen(args, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        t0 = time.time()
        try:
            while time.time() - t0 < 300 and not until():
                if p.poll() is not None:
                    pytest.fail(f"the run ended before it could be killed {what}")
                time.sleep(0.01)
            os.killpg(p.pid, signal.SIGKILL)
        finally:
            p.wait(timeout=60)


@pytest.mark.heavy
def test_kill9_during_demos_after_cloning_and_during_ppo_resumes_to_the_uninterrupted_run(tmp_path, tiny_run):
    """Killed three times (a demo chunk written, bc.pt before any PPO checkpoint, a PPO checkpoint before the
    end), --resume continues each time from what was written and ends as the uninterrupted run did: the same
    metrics row for row (wall-clock columns excepted) and the same weights."""
    d, log = tmp_path / "run", tmp_path / "log.txt"
    args = [sys.executable, "-m", "s2r", "train", "--run-dir", str(d), "--seed", "3", *TINY]
    chunk, demos = d / "demos" / "chunk_00001.npz", d / "demos.npz"
    bc, latest = d / "checkpoints" / "bc.pt", d / "checkpoints" / "latest.pt"

    _run_until(args, log, chunk.exists, "during its demos")
    assert chunk.exists() and not demos.exists(), "the kill missed the demos"
    chunk0 = (d / "demos" / "chunk_00000.npz").stat().st_mtime
    _run_until(args + ["--resume"], log, bc.exists, "after cloning")
    assert "during its demonstrations: 2 of 4 chunks written" in log.read_text()
    assert bc.exists() and not latest.exists(), "the kill missed the window between bc.pt and latest.pt"
    demos_mtime, bc_mtime = demos.stat().st_mtime, bc.stat().st_mtime

    def mid_ppo():
        try:
            return latest.exists() and 1 <= torch.load(latest, weights_only=False)["update"] < 3
        except Exception:  # noqa: BLE001  (the file being replaced as it is read)
            return False

    _run_until(args + ["--resume"], log, mid_ppo, "during PPO")
    assert "from bc.pt at update 0" in log.read_text()
    killed_at = torch.load(latest, weights_only=False)["update"]
    r = run_cli("train", "--run-dir", str(d), "--seed", "3", *TINY, "--resume", timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert f"from latest.pt at update {killed_at}" in r.stdout
    # no phase ran twice: the demos and the cloned policy are the files the earlier runs wrote
    assert demos.stat().st_mtime == demos_mtime and bc.stat().st_mtime == bc_mtime and chunk0 < demos_mtime
    assert not (d / "demos").exists()  # the chunks are gone once demos.npz holds them
    ref, got = read_metrics(tiny_run), read_metrics(d)
    assert [x["global_step"] for x in got] == [x["global_step"] for x in ref] == ["0", "32", "64", "96"]
    for a, b in zip(got, ref):
        for k in set(a) - WALL_CLOCK:
            if a[k] == "" or b[k] == "" or k in EXACT:
                assert a[k] == b[k], (a["update"], k)
            else:
                # counts exact; the rest to 1e-3: a run resumed inside PPO reproduces the uninterrupted one's
                # episode returns to ~3e-4 (relative), not to the bit (cause not found: docs/decisions.md), and
                # approx_kl and explained variances amplify float noise (1 - a ratio; (r - 1) - log r)
                rel = 1e-3 if k in STRICT else 1e-2
                assert float(a[k]) == pytest.approx(float(b[k]), rel=rel, abs=1e-6), (a["update"], k)
    assert len(list((d / "dagger").glob("*.npz"))) == 3  # the aggregate set's chunks, one per update
    ca, cb = (torch.load(x / "checkpoints" / "latest.pt", weights_only=False) for x in (d, tiny_run))
    for key in ("model", "online"):
        for name, w in ca[key].items():
            assert torch.allclose(w, cb[key][name], atol=1e-4), (key, name)


def test_a_checkpoint_from_before_time_left_loads_and_its_critic_computes_what_it_did():
    from s2r.checkpoint import load_weights
    from s2r.models import ModelConfig, build_agent

    torch.manual_seed(0)
    agent = build_agent(ModelConfig(), 64, False)
    old = {k: v.clone() for k, v in agent.state_dict().items()}
    old["critic.0.weight"] = old["critic.0.weight"][:, :-1]  # a 13-input privileged state, as before
    fresh = build_agent(ModelConfig(), 64, False)
    load_weights(fresh, old)
    feat, state, priv = torch.randn(4, agent.critic[0].in_features - 16 - 14), torch.randn(4, 16), torch.randn(4, 14)
    other = priv.clone()
    other[:, -1] = 0.3  # another time_left: the loaded critic does not read it yet
    assert torch.equal(fresh.value(feat, state, priv), fresh.value(feat, state, other))
    assert torch.equal(fresh.actor_mean(feat, state), agent.actor_mean(feat, state))


def test_a_plain_actors_weights_start_a_residual_one_that_acts_as_it_did():
    from s2r.checkpoint import load_weights
    from s2r.models import ModelConfig, build_agent

    torch.manual_seed(0)
    plain = build_agent(ModelConfig(residual_hidden=0), 64, False)
    res = build_agent(ModelConfig(residual_hidden=16), 64, False)
    load_weights(res, plain.state_dict())
    image = torch.randint(0, 256, (4, 64, 64, 3), dtype=torch.uint8)
    state = torch.randn(4, plain.state_dim) * 0.1
    with torch.no_grad():
        assert torch.equal(res(image, state), plain(image, state))
    res.tune_residual_only()
    learns = {n.split(".")[0] + ("." + n.split(".")[1] if n.startswith("actor.") else "")
              for n, p in res.named_parameters() if p.requires_grad}
    assert learns == {"actor.residual", "critic", "log_std"}


def test_resuming_a_whole_network_run_with_the_residual_default_is_refused_in_one_line(tmp_path):
    from s2r.errors import UserError
    from s2r.models import ModelConfig
    from s2r.train.checkpoint import check_resumable
    from s2r.train.config import TrainConfig, to_dict

    saved = to_dict(TrainConfig(run_dir=tmp_path))
    saved["model"].pop("residual_hidden")  # as a run of 2026-12-17 saved it
    with pytest.raises(UserError, match="--residual-hidden 64 differs from the run's 0"):
        check_resumable(saved, TrainConfig(run_dir=tmp_path))
    check_resumable(saved, TrainConfig(run_dir=tmp_path, model=ModelConfig(residual_hidden=0)))  # its own shape


def test_the_bc_term_clones_teacher_steps_always_and_the_learners_visits_only_with_relabel(tmp_path):
    from s2r import contract
    from s2r.models import build_agent
    from s2r.train.config import TrainConfig
    from s2r.train.losses import Weights, minibatch_loss

    torch.manual_seed(0)
    n, na = 8, len(contract.ACTION)
    agent = build_agent(TrainConfig(run_dir=tmp_path).model, 64, False)
    torch.manual_seed(0)  # the batch does not depend on how many weights the network drew
    mb = dict(rgb=torch.randint(0, 256, (n, 64, 64, 3), dtype=torch.uint8), state=torch.randn(n, len(contract.STATE)),
              priv=torch.randn(n, len(contract.PRIV)), expert=torch.rand(n, na) * 2 - 1,
              visible=torch.ones(n, dtype=torch.bool), actions=torch.zeros(n, na), logprobs=torch.zeros(n),
              advantages=torch.randn(n), returns=torch.randn(n), values=torch.zeros(n),
              learner=torch.tensor([True] * 6 + [False] * 2))
    demo = {k: mb[k] for k in ("rgb", "state", "priv", "expert", "visible")}
    w = Weights(pg=0.0, bc=1.0, lr=1e-4)

    def bc(relabel: bool, rows: slice) -> list[float]:
        cfg = TrainConfig(run_dir=tmp_path, relabel=relabel)
        moved = dict(mb, expert=mb["expert"].clone())
        moved["expert"][rows] = -moved["expert"][rows]  # other labels on these rows only
        with torch.no_grad():
            return [minibatch_loss(agent, x, demo, cfg, w)[1]["bc_loss"].item() for x in (mb, moved)]

    assert TrainConfig(run_dir=tmp_path).relabel is False  # the recipe: no relabelled visits
    same, moved = bc(False, slice(0, 6))
    assert same == pytest.approx(moved, abs=1e-7)  # the learner's own steps: their labels do not count
    same, moved = bc(False, slice(6, 8))
    assert abs(same - moved) > 1e-3  # the teacher's steps: cloned
    same, moved = bc(True, slice(0, 6))
    assert abs(same - moved) > 1e-3  # --relabel: the learner's visits cloned too (DAgger)


@pytest.mark.heavy
def test_a_residual_actor_fine_tunes_its_correction_alone_and_exports(tmp_path, tiny_run):
    from s2r.checkpoint import load_agent

    d = tmp_path / "res"
    d.mkdir()
    (d / "demos.npz").symlink_to(tiny_run / "demos.npz")  # the same demos: no second collection
    bc = tiny_run / "checkpoints" / "bc.pt"
    plain = [a for a in TINY if a != "--relabel"]
    r = run_cli("train", "--run-dir", str(d), "--seed", "3", "--init-from", str(bc), "--pg-gate", "0", *plain,
                timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    base = torch.load(bc, weights_only=False)["model"]
    assert base["actor.residual.4.weight"].abs().max() == 0  # cloning leaves the correction at zero
    ck = torch.load(d / "checkpoints" / "latest.pt", weights_only=False)
    for key in ("model", "online"):
        w = ck[key]
        for name, v in base.items():  # the encoder, the clone and its aux head: exactly as cloned
            if not name.startswith(("critic.", "log_std", "actor.residual.")):
                assert torch.equal(w[name], v), name
        assert w["actor.residual.4.weight"].abs().max() > 0  # the correction learned
    r = run_cli("export", "--checkpoint", str(d / "checkpoints" / "latest.pt"), "--out", str(tmp_path / "b"),
                "--reference-episodes", "2")
    assert r.returncode == 0, r.stderr[-3000:]
    bundle = torch.jit.load(str(tmp_path / "b" / "policy.pt"))
    agent, _ = load_agent(ck)
    g = torch.Generator().manual_seed(0)
    image = torch.randint(0, 256, (3, 64, 64, 3), dtype=torch.uint8, generator=g)
    state = torch.randn(3, agent.state_dim, generator=g) * 0.1
    with torch.no_grad():
        assert torch.allclose(bundle.head(bundle.feature_maps(image), state),
                              agent.actor_mean(agent.features(image), state), atol=1e-5)
