"""GAN training: one cycle updates both nets, exact resume, snapshots, divergence stop, DDP on CPU."""
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from actformer import train as T
from actformer.checkpoint import load_checkpoint
from actformer.config import ConfigError, from_dict
from actformer.data.dataset import load_dataset
from actformer.sequence import rotate_y

SMALL = {"name": "small", "model": {"persons": 2, "num_classes": 2, "embed_dim": 32, "num_heads": 4, "depth": 1},
         "train": {"batch_size": 4, "checkpoint_every": 1, "ema": 0.9, "seed": 3}}


def small_config(tmp_path, data, **train):
    cfg = {**SMALL, "data": str(data), "train": {**SMALL["train"], **train}}
    path = tmp_path / "small.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def flat(sd):
    return {k: v.clone() for k, v in sd.items() if torch.is_tensor(v)}


def test_one_cycle_changes_both_nets(tiny_dataset, tmp_path):
    data = tiny_dataset(persons=2)
    cfg = from_dict({**SMALL, "data": str(data)})
    tr = T.Trainer(cfg, load_dataset(data), tmp_path / "run")
    g0, d0 = flat(tr.G.state_dict()), flat(tr.D.state_dict())
    e0 = flat(tr.G_ema.state_dict())
    stats = tr.cycle()
    assert all(np.isfinite(stats[k]) for k in ("loss_d", "loss_g", "d_real", "d_fake"))
    changed = lambda a, b: any(not torch.equal(a[k], b[k]) for k in a if a[k].is_floating_point())
    assert changed(g0, flat(tr.G.state_dict()))
    assert changed(d0, flat(tr.D.state_dict()))
    assert changed(e0, flat(tr.G_ema.state_dict()))


@pytest.mark.parametrize("train", [{"augment": 0.0}, {"augment": 0.5},
                                   {"scene_mirror": 0.5, "scene_rotate": 30.0, "scene_speed": 0.15}])
def test_resume_is_bit_exact(tiny_dataset, tmp_path, train):
    data = tiny_dataset(persons=2)
    cfg = small_config(tmp_path, data, **train)
    assert T.main(["--config", str(cfg), "--steps", "4", "--out", str(tmp_path / "a"), "--no-progress"]) == 0
    assert T.main(["--config", str(cfg), "--steps", "2", "--out", str(tmp_path / "b"), "--no-progress"]) == 0
    assert T.main(["--config", str(cfg), "--resume", "--steps", "4", "--out", str(tmp_path / "b"), "--no-progress"]) == 0
    a, b = T.load_checkpoint(tmp_path / "a" / "last.pt"), T.load_checkpoint(tmp_path / "b" / "last.pt")
    assert a["step"] == b["step"] == 4
    for key in ("G", "D", "G_ema"):
        for name, tensor in a[key].items():
            assert torch.equal(tensor, b[key][name]), f"{key}.{name} differs after resume"
    assert [h["loss_d"] for h in a["history"]] == [h["loss_d"] for h in b["history"]]
    assert (tmp_path / "b" / "log.csv").exists() and (tmp_path / "b" / "loss.png").exists()


def test_snapshot_is_compact_and_resumable(tiny_dataset, tmp_path):
    data = tiny_dataset(persons=1)
    cfg = small_config(tmp_path, data)
    yaml_cfg = yaml.safe_load(cfg.read_text())
    yaml_cfg["model"]["persons"] = 1
    cfg.write_text(yaml.safe_dump(yaml_cfg))
    assert T.main(["--config", str(cfg), "--steps", "2", "--out", str(tmp_path / "r"), "--no-progress"]) == 0
    full = T.load_checkpoint(tmp_path / "r" / "last.pt")
    snap = T.snapshot(full)
    assert all(v.dtype == torch.float16 for v in snap["G"].values() if v.is_floating_point())
    T.atomic_save(snap, tmp_path / "snap.pt")
    assert (tmp_path / "snap.pt").stat().st_size < 0.6 * (tmp_path / "r" / "last.pt").stat().st_size
    assert T.main(["--config", str(cfg), "--resume", str(tmp_path / "snap.pt"), "--steps", "3", "--d-steps", "1",
                   "--out", str(tmp_path / "r2"), "--no-progress"]) == 0
    resumed = T.load_checkpoint(tmp_path / "r2" / "last.pt")
    assert resumed["step"] == 3
    assert resumed["config"]["train"]["d_steps"] == 1   # a command-line setting wins over the snapshot's config


def test_snapshot_with_moments_continues_adam(tiny_dataset, tmp_path):
    """A snapshot with --with-moments resumes Adam's running averages (bf16 second moments): the
    next step lands much closer to the uninterrupted run's than a restart of Adam does."""
    data = tiny_dataset(persons=2)
    cfg = small_config(tmp_path, data, betas=[0.0, 0.999])
    assert T.main(["--config", str(cfg), "--steps", "3", "--out", str(tmp_path / "a"), "--no-progress"]) == 0
    full = T.load_checkpoint(tmp_path / "a" / "last.pt")
    with_m, without = T.snapshot(full, with_moments=True), T.snapshot(full)
    st = with_m["opt_g"]["state"][0]
    assert with_m["opt_g"]["compact"] and st["exp_avg_sq"].dtype == torch.bfloat16 and "exp_avg" not in st  # beta1 = 0
    torch.testing.assert_close(st["exp_avg_sq"].float(), full["opt_g"]["state"][0]["exp_avg_sq"], rtol=1e-2, atol=0)
    T.atomic_save(with_m, tmp_path / "m.pt")
    T.atomic_save(without, tmp_path / "n.pt")
    full_size = (tmp_path / "a" / "last.pt").stat().st_size
    assert (tmp_path / "n.pt").stat().st_size < (tmp_path / "m.pt").stat().st_size < 0.75 * full_size
    runs = {}
    for name, src in (("full", tmp_path / "a" / "last.pt"), ("moments", tmp_path / "m.pt"), ("restart", tmp_path / "n.pt")):
        assert T.main(["--config", str(cfg), "--resume", str(src), "--steps", "4", "--out", str(tmp_path / name), "--no-progress"]) == 0
        runs[name] = T.load_checkpoint(tmp_path / name / "last.pt")
    dist = lambda a, b: sum(float((a["G"][k].float() - b["G"][k].float()).abs().sum()) for k in a["G"] if a["G"][k].is_floating_point())
    assert runs["moments"]["step"] == 4
    assert dist(runs["moments"], runs["full"]) < 0.5 * dist(runs["restart"], runs["full"])


def test_divergence_stops_and_keeps_last_checkpoint(tiny_dataset, tmp_path, monkeypatch):
    data = tiny_dataset(persons=2)
    cfg = small_config(tmp_path, data)
    out = tmp_path / "run"
    assert T.main(["--config", str(cfg), "--steps", "1", "--out", str(out), "--no-progress"]) == 0
    before = (out / "last.pt").read_bytes()
    real_cycle = T.Trainer.cycle

    def poisoned(self):
        with torch.no_grad():
            next(self.D.parameters()).fill_(float("nan"))
        return real_cycle(self)
    monkeypatch.setattr(T.Trainer, "cycle", poisoned)
    assert T.main(["--config", str(cfg), "--resume", "--steps", "3", "--out", str(out), "--no-progress"]) == 3
    assert (out / "last.pt").read_bytes() == before


def test_bad_inputs_give_clear_errors(tiny_dataset, tmp_path):
    data = tiny_dataset(persons=1)
    cfg = small_config(tmp_path, data)  # config says 2 persons, the data has 1
    with pytest.raises(Exception, match="persons"):
        T.main(["--config", str(cfg), "--steps", "1", "--out", str(tmp_path / "x"), "--no-progress"])
    with pytest.raises(FileNotFoundError, match="not found"):
        T.main(["--config", str(cfg), "--data", str(tmp_path / "nope.npz"), "--steps", "1", "--no-progress"])
    (tmp_path / "broken.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="broken.pt"):
        T.load_checkpoint(tmp_path / "broken.pt")


def test_ddp_two_cpu_processes_stay_in_sync(tiny_dataset, tmp_path):
    data = tiny_dataset(persons=2)
    cfg = small_config(tmp_path, data)
    torchrun = Path(sys.executable).with_name("torchrun")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([str(torchrun), "--nproc_per_node", "2", "--master_port", str(29500 + os.getpid() % 1000),
                           "-m", "actformer.train", "--config", str(cfg), "--steps", "2", "--out", str(tmp_path / "ddp"),
                           "--no-progress", "--device", "cpu"], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "2 ranks in sync: max |weight-sum diff| = 0" in proc.stderr
    assert T.load_checkpoint(tmp_path / "ddp" / "last.pt")["step"] == 2


def test_augment_turns_and_shifts_whole_scenes_differentiably():
    from actformer.generator import channels_to_motion
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(64, 6, 25, 60)
    x = x / torch.linalg.vector_norm(x.view(64, 2, 3, 25, 60), dim=2, keepdim=True).view(64, 2, 1, 25, 60).expand(64, 2, 3, 25, 60).reshape(x.shape)
    assert torch.equal(T.augment(x, 2, 0.0, gen), x)                # off: the paper's training
    x.requires_grad_(True)
    y = T.augment(x, 2, 0.6, gen)
    m0, m1 = channels_to_motion(x.detach(), 2), channels_to_motion(y.detach(), 2)  # [B, P, T, 25, 3]
    # limb vectors keep unit length, heights never change, partners keep their distance
    assert torch.allclose(m1[..., 1:, :].norm(dim=-1), torch.ones(()), atol=1e-5)
    assert torch.equal(m1[..., 1], m0[..., 1])
    gap = lambda m: (m[:, 0, :, 0] - m[:, 1, :, 0]).norm(dim=-1)
    assert torch.allclose(gap(m1), gap(m0), atol=1e-5)
    changed = (m1 - m0).abs().amax(dim=(1, 2, 3, 4)) > 1e-6
    assert 0.3 < changed.float().mean() < 1.0                        # some samples left as they are
    y.sum().backward()
    assert x.grad is not None and torch.isfinite(x.grad).all()


def test_finetune_switches_the_discriminator_and_keeps_the_generator(tiny_dataset, tmp_path):
    """A legacy run fine-tuned with the official discriminator: the generator (and its EMA) start
    exactly from the source weights and keep the source's form, the discriminator takes the paper's
    form with the source's raw weights and re-converged spectral norms, the step count goes on and
    the lineage names the source."""
    from actformer.config import LEGACY_NETWORKS, from_checkpoint_dict
    from actformer.discriminator import Discriminator
    from actformer.layers import raw_weight
    data = tiny_dataset(persons=2)
    cfg = small_config(tmp_path, data)
    assert T.main(["--config", str(cfg), "--networks", "legacy", "--steps", "2", "--out", str(tmp_path / "src"), "--no-progress"]) == 0
    src = T.load_checkpoint(tmp_path / "src" / "last.pt")
    out = tmp_path / "ft"
    trainer_args = ["--config", str(cfg), "--finetune-from", str(tmp_path / "src" / "last.pt"), "--networks", "paper",
                    "--out", str(out), "--no-progress"]
    assert T.main(trainer_args + ["--steps", "2"]) == 0          # nothing to do: already at step 2
    ft = T.load_checkpoint(out / "last.pt")
    for key in ("G", "G_ema"):
        for name, tensor in src[key].items():
            assert torch.equal(tensor, ft[key][name]), f"{key}.{name} changed"
    m = from_checkpoint_dict(ft["config"]).model
    assert (m.d_spectral_norm, m.d_flow, m.d_final_pad) == ("layer", "backward", 1)
    assert (m.g_final_norm_sn, m.init) == (LEGACY_NETWORKS["g_final_norm_sn"], LEGACY_NETWORKS["init"])
    d = Discriminator(m)
    d.load_state_dict({k: v.float() for k, v in ft["D"].items()})
    conv = d.layers[0].conv
    src_raw = src["D"]["layers.0.conv.parametrizations.weight.original"]
    assert torch.equal(raw_weight(conv), src_raw.float())
    stacked = src_raw.float().reshape(src_raw.shape[0], -1)
    with torch.no_grad():
        sigma = torch.linalg.matrix_norm(stacked, ord=2)
        assert torch.allclose(conv.weight.reshape(stacked.shape), stacked / sigma, rtol=1e-2, atol=1e-5)
    assert ft["step"] == 2 and ft["lineage"][0]["step"] == 2
    assert ft["lineage"][0]["networks"]["d_spectral_norm"] == "joint"
    assert T.main(trainer_args[:2] + trainer_args[6:] + ["--resume", "--steps", "3"]) == 0   # and it trains on
    after = T.load_checkpoint(out / "last.pt")
    assert after["step"] == 3 and len(after["history"]) == 3 and after["lineage"] == ft["lineage"]
    key = "output_proj.parametrizations.weight.original"
    assert not torch.equal(after["G"][key], src["G"][key])


def test_finetune_and_resume_are_exclusive(tiny_dataset, tmp_path):
    data = tiny_dataset(persons=2)
    cfg = small_config(tmp_path, data)
    with pytest.raises(T.ConfigError, match="--finetune-from"):
        T.main(["--config", str(cfg), "--finetune-from", "x.pt", "--resume", "--steps", "1", "--no-progress"])


def test_minutes_stops_and_saves_where_it_got(tiny_dataset, tmp_path, capsys):
    data = tiny_dataset(persons=2)
    cfg = small_config(tmp_path, data)
    assert T.main(["--config", str(cfg), "--steps", "1000000", "--minutes", "0.01", "--out", str(tmp_path / "r"), "--no-progress"]) == 0
    ckpt = T.load_checkpoint(tmp_path / "r" / "last.pt")
    assert 1 <= ckpt["step"] < 1000000
    assert "time limit (0.01 min) reached" in capsys.readouterr().err
    with pytest.raises(T.ConfigError, match="--minutes must be > 0"):
        T.main(["--config", str(cfg), "--minutes", "0", "--out", str(tmp_path / "x"), "--no-progress"])
    with pytest.raises(T.ConfigError, match="--config is needed"):
        T.main(["--steps", "1", "--out", str(tmp_path / "x"), "--no-progress"])


def test_train_burst_script_leaves_a_snapshot_the_cpu_resumes(tiny_dataset, tmp_path):
    """scripts/train-burst.sh (for short GPU leases, run here on the CPU): trains a snapshot on for a
    wall-clock budget without --config or --data (both from the snapshot), leaves the snapshot with
    Adam's moments in parts under the size limit, the log, the plot and burst.json; the parts joined
    resume here."""
    data = tiny_dataset(persons=2)
    cfg = small_config(tmp_path, data)
    assert T.main(["--config", str(cfg), "--steps", "2", "--out", str(tmp_path / "r"), "--no-progress"]) == 0
    T.atomic_save(T.snapshot(T.load_checkpoint(tmp_path / "r" / "last.pt"), with_moments=True), tmp_path / "small.pt")
    out = tmp_path / "out"
    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "BURST_PART_KB": "64", "PYTHONPATH": str(root / "export")}
    res = subprocess.run(["bash", str(root / "scripts" / "train-burst.sh"), str(tmp_path / "small.pt"), "0.03", str(out)],
                         cwd=root, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    parts = sorted(out.glob("small.pt.part-*"))
    assert len(parts) >= 2 and all(p.stat().st_size <= 64 * 1024 for p in parts)
    assert (out / "log.csv").exists() and (out / "loss.png").exists()
    info = __import__("json").loads((out / "burst.json").read_text())
    assert info["from_step"] == 2 and info["to_step"] > 2 and info["device"] == "cpu" and info["seconds_per_step"] > 0
    joined = tmp_path / "joined.pt"
    joined.write_bytes(b"".join(p.read_bytes() for p in parts))
    snap = T.load_checkpoint(joined)
    assert snap["step"] == info["to_step"] and snap["opt_g"]["compact"]
    assert T.main(["--resume", str(joined), "--steps", str(info["to_step"] + 1), "--out", str(tmp_path / "cpu"), "--no-progress"]) == 0
    assert T.load_checkpoint(tmp_path / "cpu" / "last.pt")["step"] == info["to_step"] + 1


def test_learning_rates_from_the_command_line_win_on_resume(tiny_dataset, tmp_path):
    data = tiny_dataset(persons=2)
    cfg = small_config(tmp_path, data)
    assert T.main(["--config", str(cfg), "--steps", "1", "--out", str(tmp_path / "r"), "--no-progress"]) == 0
    assert T.main(["--resume", str(tmp_path / "r" / "last.pt"), "--steps", "2", "--lr-g", "5e-5", "--lr-d", "1e-4",
                   "--out", str(tmp_path / "r2"), "--no-progress"]) == 0
    ckpt = T.load_checkpoint(tmp_path / "r2" / "last.pt")
    assert ckpt["config"]["train"]["lr_g"] == 5e-5 and ckpt["config"]["train"]["lr_d"] == 1e-4
    assert [g["lr"] for g in ckpt["opt_g"]["param_groups"]] == [5e-5]
    assert [g["lr"] for g in ckpt["opt_d"]["param_groups"]] == [1e-4]


def test_finetune_can_keep_the_per_joint_gain(tiny_dataset, tmp_path):
    """--networks paper --d-spectral-norm joint: the official flow and padding over the legacy
    per-joint spectral norm, so the discriminator's function stays close to the one the generator
    was trained against (each joint's block at operator norm 1 again); only with --finetune-from."""
    from actformer.config import from_checkpoint_dict
    from actformer.discriminator import Discriminator
    from actformer.layers import raw_weight
    data = tiny_dataset(persons=2)
    cfg = small_config(tmp_path, data)
    assert T.main(["--config", str(cfg), "--networks", "legacy", "--steps", "2", "--out", str(tmp_path / "src"), "--no-progress"]) == 0
    assert T.main(["--config", str(cfg), "--finetune-from", str(tmp_path / "src" / "last.pt"), "--networks", "paper",
                   "--d-spectral-norm", "joint", "--steps", "2", "--out", str(tmp_path / "ft"), "--no-progress"]) == 0
    ft = T.load_checkpoint(tmp_path / "ft" / "last.pt")
    m = from_checkpoint_dict(ft["config"]).model
    assert (m.d_spectral_norm, m.d_flow, m.d_final_pad) == ("joint", "backward", 1)
    d = Discriminator(m)
    d.load_state_dict({k: v.float() for k, v in ft["D"].items()})
    layer = d.layers[1]
    raw = raw_weight(layer.conv)
    with torch.no_grad():
        blocks = layer.conv.weight.reshape(layer.in_nodes, raw.shape[0] // layer.in_nodes, -1)
        norms = torch.linalg.matrix_norm(blocks, ord=2)
    assert torch.allclose(norms, torch.ones_like(norms), atol=2e-2), norms
    with pytest.raises(T.ConfigError, match="only with --finetune-from"):
        T.main(["--config", str(cfg), "--d-spectral-norm", "joint", "--steps", "1", "--out", str(tmp_path / "x"), "--no-progress"])


def test_finetune_adds_pair_features_without_changing_what_the_discriminator_says(tiny_dataset, tmp_path):
    """--finetune-from CKPT --pair-features: the trained discriminator gains the partner-offset
    inputs with zero weights, so at the switch it gives the source's logits; training then uses
    them. A resumed run cannot change its input."""
    from actformer.config import from_checkpoint_dict
    from actformer.discriminator import Discriminator
    from actformer.layers import reconverge_spectral_norms
    data = tiny_dataset(persons=2)
    cfg = small_config(tmp_path, data)
    assert T.main(["--config", str(cfg), "--steps", "2", "--out", str(tmp_path / "src"), "--no-progress"]) == 0
    args = ["--config", str(cfg), "--finetune-from", str(tmp_path / "src" / "last.pt"), "--pair-features",
            "--out", str(tmp_path / "ft"), "--no-progress"]
    assert T.main(args + ["--steps", "2"]) == 0                     # the switch alone, no step
    src, ft = T.load_checkpoint(tmp_path / "src" / "last.pt"), T.load_checkpoint(tmp_path / "ft" / "last.pt")

    def discriminator(ckpt):
        d = Discriminator(from_checkpoint_dict(ckpt["config"]).model)
        d.load_state_dict({k: v.float() for k, v in ckpt["D"].items()})
        return reconverge_spectral_norms(d, power_iterations=300).eval()   # the same sigma estimates for both

    d_src, d_ft = discriminator(src), discriminator(ft)
    assert d_ft.cfg.d_pair_features and not d_src.cfg.d_pair_features
    assert ft["lineage"][-1]["networks"]["d_pair_features"] is False   # the lineage says where they joined
    x, cls = torch.randn(4, 6, 25, 60) * 0.3, torch.zeros(4, dtype=torch.long)
    with torch.no_grad():
        assert torch.allclose(d_ft(x, cls), d_src(x, cls), rtol=1e-4, atol=1e-4)
    key = "layers.0.conv.parametrizations.weight.original"
    wide = ft["D"][key]
    assert wide.shape[1] == 24 and not wide[:, 6:12].any() and not wide[:, 18:].any()
    assert T.main(args[:2] + args[5:] + ["--resume", "--steps", "4"]) == 0   # and it learns to read them
    after = T.load_checkpoint(tmp_path / "ft" / "last.pt")
    assert after["D"][key][:, 6:12].abs().sum() > 0
    with pytest.raises(T.ConfigError, match="--finetune-from"):
        T.main(["--config", str(cfg), "--resume", str(tmp_path / "src" / "last.pt"), "--pair-features", "--steps", "3",
                "--out", str(tmp_path / "x"), "--no-progress"])


def test_finetune_to_legacy_discriminator_keeps_the_generator_form(tiny_dataset, tmp_path):
    """--networks legacy on a fine-tune changes only the discriminator's keys; the generator's stay
    as its checkpoint was trained (the whole-config legacy switch is for fresh runs)."""
    from actformer.config import LEGACY_NETWORKS, from_checkpoint_dict
    data = tiny_dataset(persons=2)
    cfg = small_config(tmp_path, data)
    assert T.main(["--config", str(cfg), "--steps", "1", "--out", str(tmp_path / "src"), "--no-progress"]) == 0
    assert T.main(["--config", str(cfg), "--finetune-from", str(tmp_path / "src" / "last.pt"), "--networks", "legacy",
                   "--steps", "1", "--out", str(tmp_path / "ft"), "--no-progress"]) == 0
    m = from_checkpoint_dict(T.load_checkpoint(tmp_path / "ft" / "last.pt")["config"]).model
    assert (m.d_spectral_norm, m.d_flow, m.d_final_pad) == tuple(LEGACY_NETWORKS[k] for k in ("d_spectral_norm", "d_flow", "d_final_pad"))
    assert (m.g_final_norm_sn, m.init) == (True, "paper")


def test_r1_penalty_is_the_squared_input_gradient_and_descends_it():
    # a linear critic D(x) = <w, x>: grad_x D = w for every sample, so R1 = |w|^2 and d R1 / dw = 2w
    w = torch.randn(3, 25, 4, requires_grad=True)
    x = torch.randn(5, 3, 25, 4, requires_grad=True)
    r1 = T.r1_penalty((x * w).flatten(1).sum(1), x)
    assert torch.allclose(r1, w.detach().square().sum())
    (g,) = torch.autograd.grad(r1, w)
    assert torch.allclose(g, 2 * w.detach())


def assert_resume_adds_log_column(tmp_path, data, flag, value, column):
    """An option switched on at a resume from the command line: the log gains its column, the rows
    logged before it leave it empty. Returns the config path (for the caller's bad-value check)."""
    path = small_config(tmp_path, data)
    assert T.main(["--config", str(path), "--steps", "1", "--out", str(tmp_path / "r"), "--no-progress"]) == 0
    assert T.main(["--config", str(path), "--resume", "--steps", "2", flag, value,
                   "--out", str(tmp_path / "r"), "--no-progress"]) == 0
    rows = (tmp_path / "r" / "log.csv").read_text().splitlines()
    assert rows[0].endswith(f",{column}") and rows[1].endswith(",") and not rows[2].endswith(",")
    return path


def test_r1_smooths_the_discriminator_and_logs_on_resume(tiny_dataset, tmp_path):
    data = tiny_dataset(persons=2)
    runs = {}
    for gamma in (0.0, 500.0):
        cfg = from_dict({**SMALL, "data": str(data), "train": {**SMALL["train"], "r1": gamma, "d_steps": 2}})
        tr = T.Trainer(cfg, load_dataset(data), tmp_path / f"run{gamma}")
        for _ in range(6):
            stats = tr.cycle()
        x, _ = tr.feeder.sample_batch(16, np.random.default_rng(0))
        x.requires_grad_(True)
        labels = torch.zeros(16, dtype=torch.long)
        runs[gamma] = (T.r1_penalty(tr.D(x, labels), x).item(), stats)
    assert "r1" not in runs[0.0][1] and np.isfinite(runs[500.0][1]["r1"])
    assert runs[500.0][0] < 0.5 * runs[0.0][0], runs        # the penalty flattened D around real data
    cfg = assert_resume_adds_log_column(tmp_path, data, "--r1", "1.0", "r1")
    with pytest.raises(T.ConfigError, match="r1"):
        T.main(["--config", str(cfg), "--r1", "-1", "--steps", "1", "--out", str(tmp_path / "bad"), "--no-progress"])


def test_mode_seeking_ratio_and_its_penalty_push_paired_clips_apart():
    g = torch.Generator().manual_seed(0)
    x1, x2 = torch.randn(4, 6, 25, 8, generator=g), torch.randn(4, 6, 25, 8, generator=g)
    z1, z2 = torch.randn(4, 5, 8, generator=g), torch.randn(4, 5, 8, generator=g)
    ratio = T.mode_seeking_ratio(x1, x2, z1, z2)
    assert torch.isclose(ratio, (x1 - x2).abs().mean() / (z1 - z2).abs().mean())
    x1.requires_grad_(True)
    (grad,) = torch.autograd.grad(1 / T.mode_seeking_ratio(x1, x2, z1, z2), x1)
    assert T.mode_seeking_ratio(x1.detach() - 0.1 * grad, x2, z1, z2) > ratio   # descending it spreads the clips


def test_mode_seeking_pairs_labels_logs_its_ratio_and_checks_the_batch(tiny_dataset, tmp_path):
    data = tiny_dataset(persons=2)
    cfg = from_dict({**SMALL, "data": str(data), "train": {**SMALL["train"], "mode_seeking": 1.0, "d_steps": 1}})
    tr = T.Trainer(cfg, load_dataset(data), tmp_path / "ms")
    seen = []
    g_train = tr.G_train
    tr.G_train = lambda y, z: (seen.append(y.clone()), g_train(y, z))[1]
    before = flat(tr.G.state_dict())
    stats = tr.cycle()
    y = seen[-1]                                       # the generator step's labels
    assert torch.equal(y[:2], y[2:]) and np.isfinite(stats["ms_ratio"]) and stats["ms_ratio"] > 0
    assert any(not torch.equal(before[k], v) for k, v in flat(tr.G.state_dict()).items())
    plain = T.Trainer(from_dict({**SMALL, "data": str(data)}), load_dataset(data), tmp_path / "plain").cycle()
    assert "ms_ratio" not in plain
    with pytest.raises(ConfigError, match="batch_size must be even"):
        from_dict({**SMALL, "data": str(data), "train": {**SMALL["train"], "mode_seeking": 1.0, "batch_size": 5}})
    path = assert_resume_adds_log_column(tmp_path, data, "--mode-seeking", "0.5", "ms_ratio")
    with pytest.raises(ConfigError, match="mode_seeking"):
        T.main(["--config", str(path), "--mode-seeking", "-1", "--steps", "1", "--out", str(tmp_path / "bad"), "--no-progress"])


def test_push_partners_moves_only_the_roots_apart_along_their_separation():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(3, 6, 25, 10, generator=g) * 0.3
    x[2, [3, 5], 0] = x[2, [0, 2], 0]                     # the third couple stands on one spot
    sep = lambda v: T.partner_offset(v).norm(dim=1)
    mid = lambda v: (v[:, [3, 5], 0] + v[:, [0, 2], 0]).mean(-1)
    metres = torch.tensor([0.4, 1.0, 1.5])
    moved = T.push_partners(x, metres)
    assert torch.allclose(sep(moved), sep(x) + metres, atol=1e-5)
    assert torch.allclose(mid(moved), mid(x), atol=1e-5)               # both move, half each
    assert torch.equal(moved[:, :, 1:], x[:, :, 1:]) and torch.equal(moved[:, [1, 4]], x[:, [1, 4]])  # poses, heights
    assert torch.allclose(moved[2, 3, 0] - moved[2, 0, 0], torch.full((10,), 1.5))   # standing together: along x


def test_negative_pairs_show_the_discriminator_couples_pushed_apart_and_log_its_logit(tiny_dataset, tmp_path):
    """--negative-pairs W: each D step also reads half a batch of real windows whose partners were
    pushed 0.4-1.5 m apart, labelled as the real ones, and scores them as fake with weight W."""
    data = tiny_dataset(persons=2)
    cfg = from_dict({**SMALL, "data": str(data), "train": {**SMALL["train"], "negative_pairs": 0.5, "d_steps": 1,
                                                            "augment": 0.0}})
    tr = T.Trainer(cfg, load_dataset(data), tmp_path / "neg")
    seen = []
    d_train = tr.D_train
    tr.D_train = lambda x, y: (seen.append((x.clone(), y.clone())), d_train(x, y))[1]
    stats = tr.cycle()
    x, y = seen[0]
    b = cfg.train.batch_size
    assert x.shape[0] == b + b + b // 2 and torch.equal(y[2 * b:], y[:b // 2])
    sep = lambda v: T.partner_offset(v).norm(dim=1)
    gap = sep(x[2 * b:]) - sep(x[:b // 2])
    assert (gap > 0.4 - 1e-4).all() and (gap < 1.5 + 1e-4).all()
    assert torch.equal(x[2 * b:, :, 1:], x[:b // 2, :, 1:])             # the same poses
    assert np.isfinite(stats["d_neg"])
    assert "d_neg" not in T.Trainer(from_dict({**SMALL, "data": str(data)}), load_dataset(data), tmp_path / "p").cycle()
    with pytest.raises(ConfigError, match="negative_pairs needs model.persons >= 2"):
        from_dict({**SMALL, "model": {**SMALL["model"], "persons": 1}, "train": {**SMALL["train"], "negative_pairs": 1.0}})
    with pytest.raises(ConfigError, match="negative_pairs must be >= 0"):
        from_dict({**SMALL, "train": {**SMALL["train"], "negative_pairs": -1.0}})
    assert_resume_adds_log_column(tmp_path, data, "--negative-pairs", "0.5", "d_neg")


def test_negative_push_sets_how_far_the_negative_partners_are_pushed(tiny_dataset, tmp_path):
    data = tiny_dataset(persons=2)
    cfg = from_dict({**SMALL, "data": str(data), "train": {**SMALL["train"], "negative_pairs": 0.5, "d_steps": 1,
                                                            "augment": 0.0, "negative_push_min": 0.1,
                                                            "negative_push_max": 0.25}})
    tr = T.Trainer(cfg, load_dataset(data), tmp_path / "hard")
    seen = []
    d_train = tr.D_train
    tr.D_train = lambda x, y: (seen.append(x.clone()), d_train(x, y))[1]
    tr.cycle()
    b = cfg.train.batch_size
    sep = lambda v: T.partner_offset(v).norm(dim=1)
    gap = sep(seen[0][2 * b:]) - sep(seen[0][:b // 2])
    assert (gap > 0.1 - 1e-4).all() and (gap < 0.25 + 1e-4).all()
    path = small_config(tmp_path, data)
    out = tmp_path / "cli"
    assert T.main(["--config", str(path), "--steps", "1", "--negative-pairs", "0.5", "--negative-push", "0.2", "0.6",
                   "--out", str(out), "--no-progress"]) == 0
    saved = load_checkpoint(out / "last.pt")["config"]["train"]
    assert (saved["negative_push_min"], saved["negative_push_max"]) == (0.2, 0.6)
    with pytest.raises(ConfigError, match="negative_push_min..max must satisfy 0 < min <= max"):
        T.main(["--config", str(path), "--steps", "1", "--negative-pairs", "0.5", "--negative-push", "0.6", "0.2",
                "--out", str(tmp_path / "bad"), "--no-progress"])


def test_transfer_starts_each_person_as_the_single_person_model(tiny_dataset, tmp_path):
    """--transfer-from: a two-person run starts from a one-person model. With its fresh I-Formers'
    residual outputs zeroed and the persons' told-apart offsets removed, every person moves exactly
    as the source model does; a new class starts at the mean of the source's class embeddings."""
    from actformer.checkpoint import plain_generator
    from actformer.config import from_checkpoint_dict
    src_data, dst_data = tiny_dataset(persons=1), tiny_dataset(persons=2, num_classes=3)
    def config(name, data, **model):
        path = tmp_path / f"{name}.yaml"
        path.write_text(yaml.safe_dump({**SMALL, "data": str(data), "model": {**SMALL["model"], **model}}))
        return str(path)
    one, two = config("one", src_data, persons=1), config("two", dst_data, num_classes=3)
    assert T.main(["--config", one, "--steps", "2", "--out", str(tmp_path / "src"), "--no-progress"]) == 0
    src_path = str(tmp_path / "src" / "last.pt")
    assert T.main(["--config", two, "--transfer-from", src_path, "--steps", "0", "--out", str(tmp_path / "tr"),
                   "--no-progress"]) == 0
    src, tr = T.load_checkpoint(src_path), T.load_checkpoint(tmp_path / "tr" / "last.pt")
    assert tr["step"] == 0 and tr["lineage"][-1]["transfer"] == "single-person generator"
    m1, m2 = from_checkpoint_dict(src["config"]).model, from_checkpoint_dict(tr["config"]).model
    g1, g2 = plain_generator(m1).eval(), plain_generator(m2).eval()
    g1.load_state_dict(src["G_ema"])
    g2.load_state_dict(tr["G_ema"])
    pos = g2.pos_embed.detach()
    assert not torch.equal(pos[:, 0], pos[:, 1])                    # the persons are told apart
    cls1 = g1.class_embed.weight.detach()
    assert torch.allclose(g2.class_embed.weight[:2], cls1) and torch.allclose(g2.class_embed.weight[2], cls1.mean(0))
    with torch.no_grad():
        g2.pos_embed.copy_(g1.pos_embed.expand_as(pos))
        for kind, block in zip(g2.block_kinds, g2.blocks):
            for lin in (block.attn.proj, block.fc2) if kind == "I" else ():
                lin.weight.zero_()
                lin.bias.zero_()
        noise, labels = torch.randn(3, m1.latent_size, m1.frames), torch.tensor([0, 1, 1])
        a, b = g1(labels, noise), g2(labels, noise)
    assert torch.allclose(b[:, 0], a[:, 0], atol=1e-5) and torch.allclose(b[:, 1], a[:, 0], atol=1e-5)
    # it trains on from there, and bad sources are named
    assert T.main(["--config", two, "--resume", "--steps", "1", "--out", str(tmp_path / "tr"), "--no-progress"]) == 0
    with pytest.raises(T.ConfigError, match="single-person"):
        T.main(["--config", two, "--transfer-from", str(tmp_path / "tr" / "last.pt"), "--out", str(tmp_path / "x"),
                "--no-progress"])
    with pytest.raises(T.ConfigError, match="embed_dim 32 vs 64"):
        T.main(["--config", config("wide", dst_data, num_classes=3, embed_dim=64), "--transfer-from", src_path,
                "--out", str(tmp_path / "y"), "--no-progress"])


def test_time_reflect_lets_the_discriminator_judge_the_clip_ends():
    """A fresh discriminator's input gradient at a clip's last 3 frames is a fraction of its
    middle's (zero-padded strided convolutions); with the clip reflected in time it is about the same.
    The reflection is invertible whichever order a sample got."""
    from actformer.config import ModelConfig
    from actformer.discriminator import Discriminator
    torch.manual_seed(0)
    d = Discriminator(ModelConfig(persons=1, num_classes=2)).eval()
    x = torch.randn(16, 3, 25, 60) * 0.1
    def edge_to_middle(transform):
        xx = x.clone().requires_grad_(True)
        d(transform(xx), torch.zeros(16, dtype=torch.long)).sum().backward()
        g = xx.grad.abs().mean(dim=(0, 1, 2))
        return float(g[-3:].mean() / g[20:40].mean())
    assert edge_to_middle(lambda v: v) < 0.5
    assert edge_to_middle(T.time_reflect) > 0.75
    y = T.time_reflect(x, torch.Generator().manual_seed(1))
    assert y.shape == (16, 3, 25, 120)
    first = torch.tensor([torch.equal(y[i, ..., :60], x[i]) for i in range(16)])
    assert 0 < int(first.sum()) < 16                                # both orders occur
    for i in range(16):
        assert torch.equal(y[i, ..., :60] if first[i] else y[i, ..., 60:], x[i])
        assert torch.equal(y[i, ..., 60:] if first[i] else y[i, ..., :60], x[i].flip(-1))


def test_repair_copy_gives_the_last_frames_the_embedding_before_them_and_resumes(tiny_dataset, tmp_path):
    """actformer.repair: a generator whose last two frames' positional embeddings stepped away
    (as the legacy-trained ones had) jumps at the clip end; repaired, those frames take the third
    last's embedding in G and its EMA, the jump shrinks, nothing else changes, the lineage names it
    and a resume fine-tunes from it."""
    from actformer import repair as R
    from actformer.checkpoint import generator_from_checkpoint
    data = tiny_dataset(persons=2)
    cfg = small_config(tmp_path, data)
    assert T.main(["--config", str(cfg), "--steps", "1", "--out", str(tmp_path / "a"), "--no-progress"]) == 0
    ckpt = T.load_checkpoint(tmp_path / "a" / "last.pt")
    gen = torch.Generator().manual_seed(0)
    for key in ("G", "G_ema"):  # the learnt outlier: the last two frames' embeddings far from the rest
        ckpt[key]["pos_embed"][-2:] += 3.0 * torch.randn(ckpt[key]["pos_embed"][-2:].shape, generator=gen)
    torch.save(ckpt, tmp_path / "jumpy.pt")

    def last_jump(c):
        g, cf = generator_from_checkpoint(c)
        torch.manual_seed(1)
        with torch.no_grad():
            out = g(torch.zeros(8, dtype=torch.long), torch.randn(8, cf.model.latent_size, cf.model.frames))
        steps = (out[:, :, 1:] - out[:, :, :-1]).norm(dim=-1).amax(dim=(1, 3))  # [B, T-1]
        return float(steps[:, -2:].mean() / steps[:, 3:-3].mean())

    assert R.main([str(tmp_path / "jumpy.pt"), "--method", "copy", "--out", str(tmp_path / "fixed.pt")]) == 0
    fixed = T.load_checkpoint(tmp_path / "fixed.pt")
    for key in ("G", "G_ema"):
        pe = fixed[key]["pos_embed"]
        assert torch.equal(pe[-1], pe[-3]) and torch.equal(pe[-2], pe[-3])
        assert torch.equal(pe[:-2], ckpt[key]["pos_embed"][:-2])
        assert all(torch.equal(v, ckpt[key][k]) for k, v in fixed[key].items() if k != "pos_embed")
    assert all(torch.equal(v, ckpt["D"][k]) for k, v in fixed["D"].items())
    assert last_jump(fixed) < 0.5 * last_jump(ckpt)
    entry = fixed["lineage"][-1]
    assert entry["step"] == 1 and "frames 58-59 set to frame 57" in entry["repair"]
    assert T.main(["--resume", str(tmp_path / "fixed.pt"), "--steps", "2", "--out", str(tmp_path / "b"), "--no-progress"]) == 0
    assert T.load_checkpoint(tmp_path / "b" / "last.pt")["lineage"][-1] == entry
    # the input is never overwritten; a bad --frames names the parameter
    assert R.main([str(tmp_path / "jumpy.pt"), "--out", str(tmp_path / "jumpy.pt")]) == 2
    with pytest.raises(ValueError, match="--frames"):
        R.repair_end_positions(ckpt, frames=0)


def test_repair_fit_smooths_both_clip_ends_and_moves_only_their_embeddings(tiny_dataset, tmp_path):
    """actformer.repair --method fit (the default): with the first and last frames' positional
    embeddings knocked far away, the clip jumps at both ends; fitted, those rows alone change (in
    G and its EMA; D and every other weight bit-identical), the end acceleration on latents it
    never saw falls to the middle's order, the other frames barely move, the lineage names it,
    and a bad --iters / --frames names the parameter."""
    from actformer import repair as R
    from actformer.checkpoint import generator_from_checkpoint
    from actformer.sampling import JointsModel, meta_from_checkpoint
    data = tiny_dataset(persons=2)
    cfg = small_config(tmp_path, data)
    assert T.main(["--config", str(cfg), "--steps", "1", "--out", str(tmp_path / "a"), "--no-progress"]) == 0
    ckpt = T.load_checkpoint(tmp_path / "a" / "last.pt")
    gen = torch.Generator().manual_seed(0)
    for key in ("G", "G_ema"):
        pe = ckpt[key]["pos_embed"]
        for rows in (slice(1, 3), slice(-2, None)):
            pe[rows] += 1.0 * torch.randn(pe[rows].shape, generator=gen)
    torch.save(ckpt, tmp_path / "jumpy.pt")

    def joints(c, key="G_ema"):
        g, cf = generator_from_checkpoint(c, use_ema=key == "G_ema")
        model = JointsModel(g, meta_from_checkpoint(c, cf)["limb_lengths"], ground=False).eval()
        torch.manual_seed(123)
        with torch.no_grad():
            return model(torch.zeros(16, dtype=torch.long), torch.randn(16, cf.model.latent_size, cf.model.frames))

    def end_over_middle(j):
        acc = (j[:, :, 2:] - 2 * j[:, :, 1:-1] + j[:, :, :-2]).pow(2).sum(-1)
        return float(torch.cat([acc[:, :, :4], acc[:, :, -4:]], 2).mean() / acc[:, :, 10:-10].mean())

    fixed = R.fit_end_positions(ckpt, iters=60, lr=2e-2, source="jumpy.pt")  # the CLI's default: 300 at 6e-3
    frames = 3
    for key in ("G", "G_ema"):
        pe, pe0 = fixed[key]["pos_embed"], ckpt[key]["pos_embed"]
        inner = slice(1 + frames, pe.shape[0] - frames)
        assert torch.equal(pe[0], pe0[0]) and torch.equal(pe[inner], pe0[inner])  # class token and middle kept
        assert not torch.equal(pe[1:1 + frames], pe0[1:1 + frames]) and not torch.equal(pe[-frames:], pe0[-frames:])
        assert all(torch.equal(v, ckpt[key][k]) for k, v in fixed[key].items() if k != "pos_embed")
        j0, j1 = joints(ckpt, key), joints(fixed, key)
        before, after = end_over_middle(j0), end_over_middle(j1)
        assert after < 0.3 * before, (key, before, after)
        kept = slice(frames, j0.shape[2] - frames)
        moved = (j1[:, :, kept] - j0[:, :, kept]).norm(dim=-1).mean()
        step = (j0[:, :, 1:] - j0[:, :, :-1]).norm(dim=-1).mean()
        assert moved < 0.5 * step  # the other frames move less than half a frame's motion
    assert all(torch.equal(v, ckpt["D"][k]) for k, v in fixed["D"].items())
    entry = fixed["lineage"][-1]
    assert entry["step"] == 1 and entry["source"] == "jumpy.pt" and "fitted" in entry["repair"] and "60 steps" in entry["repair"]
    assert R.main([str(tmp_path / "jumpy.pt"), "--out", str(tmp_path / "x.pt"), "--iters", "0"]) == 2
    assert R.main([str(tmp_path / "jumpy.pt"), "--out", str(tmp_path / "x.pt"), "--frames", "0"]) == 2
    assert not (tmp_path / "x.pt").exists()
    with pytest.raises(ValueError, match="--iters"):
        R.fit_end_positions(ckpt, iters=0)
    with pytest.raises(ValueError, match="--frames"):
        R.fit_end_positions(ckpt, frames=99)


def test_keep_every_keeps_the_chosen_steps_beside_last(tiny_dataset, tmp_path):
    data = tiny_dataset(persons=2)
    cfg = small_config(tmp_path, data)
    run = tmp_path / "run"
    assert T.main(["--config", str(cfg), "--steps", "5", "--keep-every", "2", "--out", str(run), "--no-progress"]) == 0
    assert sorted(p.name for p in run.glob("step-*.pt")) == ["step-2.pt", "step-4.pt"]
    kept, last = T.load_checkpoint(run / "step-2.pt"), T.load_checkpoint(run / "last.pt")
    assert kept["step"] == 2 and last["step"] == 5           # the kept file is step 2's, not a name for last.pt
    assert [h["loss_d"] for h in kept["history"]] == [h["loss_d"] for h in last["history"][:2]]
    # it is a setting of the run: a resume goes on keeping (and the run folder's last.pt gives the config)
    assert T.main(["--resume", "--steps", "6", "--out", str(run), "--no-progress"]) == 0
    assert (run / "step-6.pt").exists() and T.load_checkpoint(run / "step-6.pt")["step"] == 6
    cfg3 = small_config(tmp_path, data, checkpoint_every=2)
    with pytest.raises(ConfigError, match=re.escape("train.keep_every must be 0 (off) or a multiple of "
                                                    "train.checkpoint_every (2), got 3")):
        T.main(["--config", str(cfg3), "--steps", "2", "--keep-every", "3", "--out", str(tmp_path / "bad"), "--no-progress"])


def test_distance_wasserstein_pairs_clips_by_rank():
    x = torch.zeros(3, 6, 25, 4)
    x[:, 3, 0] = torch.tensor([2.0, 0.5, 1.0]).view(3, 1)          # person 2 this far along x
    ref = torch.zeros(3, 6, 25, 4)
    ref[:, 5, 0] = torch.tensor([0.4, 0.6, 0.8]).view(3, 1)        # along z
    assert torch.allclose(T.partner_distance(x), torch.tensor([2.0, 0.5, 1.0]))
    # sorted: 0.5-0.4, 1.0-0.6, 2.0-0.8
    assert T.distance_wasserstein(x, ref).item() == pytest.approx((0.1 + 0.4 + 1.2) / 3)


def test_distance_match_pulls_the_generated_partners_to_the_real_distance(tiny_dataset, tmp_path):
    data = tiny_dataset(persons=2)
    gaps = {}
    for w in (0.0, 20.0):
        cfg = from_dict({**SMALL, "data": str(data), "train": {**SMALL["train"], "distance_match": w, "d_steps": 1,
                                                                "lr_g": 2e-3}})
        tr = T.Trainer(cfg, load_dataset(data), tmp_path / f"dm{w}")
        for _ in range(12):
            stats = tr.cycle()
        gaps[w] = stats.get("dist_gap")
        real, _ = tr.feeder.sample_batch(16, np.random.default_rng(0))
        with torch.no_grad():
            fake = T.motion_to_channels(tr.G(torch.zeros(16, dtype=torch.long), torch.randn(16, *tr._noise(1).shape[1:])))
        gaps[w] = (gaps[w], T.distance_wasserstein(fake, real).item())
    assert gaps[0.0][0] is None and np.isfinite(gaps[20.0][0])
    assert gaps[20.0][1] < 0.75 * gaps[0.0][1], gaps                  # 0.54 against 0.80 m here
    with pytest.raises(ConfigError, match="distance_match needs model.persons >= 2"):
        from_dict({**SMALL, "model": {**SMALL["model"], "persons": 1}, "train": {**SMALL["train"], "distance_match": 1.0}})
    assert_resume_adds_log_column(tmp_path, data, "--distance-match", "1.0", "dist_gap")


def test_partner_facing_in_channels_reads_like_the_metric():
    """The generator's term measures what the evaluation reports (metrics.partner_facing), from the
    channels' unit limb directions: equal on constructed couples (face to face, back to back,
    one side on)."""
    from actformer import metrics
    from actformer.skeleton import to_canonical
    body = np.zeros((25, 3))
    body[[4, 12], 0], body[[8, 16], 0] = 0.2, -0.2      # facing +z
    body[[4, 8], 1], body[20, 1] = 0.5, 0.5
    turn = lambda b, deg: rotate_y(b, np.radians(deg))  # about the vertical, as the sequence code turns
    j = np.zeros((3, 2, 4, 25, 3))
    for i, (a, b) in enumerate([(90, -90), (-90, 90), (90, 0)]):
        j[i, 0], j[i, 1] = turn(body, a), turn(body, b) + [1.0, 0, 0]
    x = T.motion_to_channels(torch.tensor(to_canonical(j), dtype=torch.float32))
    assert torch.allclose(T.partner_facing(x), torch.tensor([1.0, -1.0, 0.5]), atol=1e-5)
    assert np.allclose(metrics.partner_facing(j), [1.0, -1.0, 0.5])


def test_facing_match_pulls_the_generated_facing_to_the_real_one(tiny_dataset, tmp_path):
    """Descending the term turns side-on couples toward a face-to-face real batch (its gradient goes
    through the limb directions, not only the roots); the trainer logs it and refuses one person."""
    torch.manual_seed(0)
    x = torch.randn(8, 6, 25, 6) * 0.3
    x[:, 3, 0] += 1.0                                   # person 2 a metre along x
    x.requires_grad_(True)
    target = torch.full((8,), 0.95)                     # a real batch that faces squarely
    opt = torch.optim.SGD([x], lr=0.5)
    before = T.partner_facing(x).mean().item()
    for _ in range(60):
        opt.zero_grad()
        T.wasserstein_1d(T.partner_facing(x), target).backward()
        opt.step()
    after = T.partner_facing(x).mean().item()
    assert after > 0.8 and after - before > 0.5, (before, after)
    data = tiny_dataset(persons=2)
    cfg = from_dict({**SMALL, "data": str(data), "train": {**SMALL["train"], "facing_match": 1.0, "d_steps": 1}})
    stats = T.Trainer(cfg, load_dataset(data), tmp_path / "fm").cycle()
    assert np.isfinite(stats["facing_gap"])
    with pytest.raises(ConfigError, match="facing_match needs model.persons >= 2"):
        from_dict({**SMALL, "model": {**SMALL["model"], "persons": 1}, "train": {**SMALL["train"], "facing_match": 1.0}})
    assert_resume_adds_log_column(tmp_path, data, "--facing-match", "1.0", "facing_gap")
