"""The networks as the paper fixes them: parameter counts, shapes, output normalisation, graphs, GP."""
import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from actformer.config import ConfigError, ModelConfig, from_dict, load_config
from actformer.discriminator import Discriminator
from actformer.generator import Generator, channels_to_motion, motion_to_channels
from actformer.gp import gp_covariance, gp_sqrt_factors
from actformer.graph import hop_kernel, ntu_pyramid
from actformer.summary import count


def test_table1_parameter_counts():
    cfg = load_config("ntu120_2p")
    assert count(Discriminator(cfg.model)) == 5_174_593
    assert count(Generator(cfg.model)) == 1_358_075          # T = 60
    cfg.model.frames = 64
    assert count(Generator(cfg.model)) == 1_359_675          # T = 64 (Table 1)


def test_summary_cli_prints_one_json_line():
    out = subprocess.run([sys.executable, "-m", "actformer.summary", "ntu120_2p", "--frames", "64"],
                         capture_output=True, text=True, check=True).stdout.strip().splitlines()
    assert len(out) == 1
    info = json.loads(out[0])
    assert info["generator_params"] == 1_359_675 and info["discriminator_params"] == 5_174_593


@pytest.mark.parametrize("persons", [1, 2, 3])
def test_shapes_and_unit_limbs(persons):
    cfg = ModelConfig(persons=persons, num_classes=5, embed_dim=40, num_heads=4, depth=1)
    g, d = Generator(cfg), Discriminator(cfg)
    assert g.block_kinds == (["T"] if persons == 1 else ["I", "T"])
    y = torch.tensor([0, 4, 2])
    out = g(y, torch.randn(3, cfg.latent_size, cfg.frames))
    assert out.shape == (3, persons, 60, 25, 3)
    norms = out[..., 1:, :].norm(dim=-1)
    assert (norms <= 1).all() and (norms > 0.9).all()   # |v| / (|v| + 1e-4): unit up to the epsilon
    x = motion_to_channels(out)
    assert x.shape == (3, persons * 3, 25, 60)
    assert torch.equal(channels_to_motion(x, persons), out)
    logits = d(x, y)
    assert logits.shape == (3,) and torch.isfinite(logits).all()


def test_persons_interact_only_through_iformer():
    """With the same latent, persons differ only by their positional embedding; the I-Former makes
    person 0's motion depend on person 1's tokens."""
    torch.manual_seed(0)
    g = Generator(ModelConfig(persons=2, num_classes=2, embed_dim=40, num_heads=4, depth=1)).eval()
    assert g.block_kinds == ["I", "T"]
    y, z = torch.tensor([1]), torch.randn(1, 120, 60)
    base = g(y, z)
    with torch.no_grad():
        g.pos_embed[:, 1] += 1.0   # perturb only person 1's embedding
    moved = g(y, z)
    assert not torch.allclose(base[:, 0], moved[:, 0])   # person 0 sees person 1


def test_skeleton_normalisation_is_exact():
    from actformer.generator import normalize_skeleton
    raw = torch.randn(2, 1, 5, 25, 3) * 3
    out = normalize_skeleton(raw)
    assert torch.equal(out[..., 0, :], raw[..., 0, :])            # root position untouched
    t = torch.tanh(raw[..., 1:, :])
    assert torch.allclose(out[..., 1:, :], t / (t.norm(dim=-1, keepdim=True) + 1e-4))
    assert torch.allclose(out[..., 1:, :].norm(dim=-1), torch.ones(2, 1, 5, 24), atol=2e-3)


def test_coarsened_vertex_sets():
    levels = ntu_pyramid(4)
    assert levels[1][1] == [0, 3, 5, 7, 9, 11, 13, 15, 17, 19, 20]
    assert levels[2][1] == [3, 5, 6, 8, 10]
    assert levels[3][1] == [4]
    # every fine joint is within one hop of a kept joint (so K = 2 hop kernels cover all joints)
    a = hop_kernel(levels[0][0], levels[1][1])
    assert ((a[0] + a[1]).sum(0) > 0).all()


def test_gp_samples_match_kernel():
    z, t = 4, 60
    factors = gp_sqrt_factors(z, t)
    cov = gp_covariance(z, t)
    assert np.allclose(factors.astype(np.float64) @ factors.transpose(0, 2, 1).astype(np.float64), cov, atol=1e-4)
    rng = np.random.default_rng(0)
    eps = rng.standard_normal((20000, z, t)).astype(np.float32)
    samples = np.einsum("ctk,nck->nct", factors, eps)
    emp = np.einsum("nci,ncj->cij", samples, samples) / len(samples)
    assert np.abs(emp - cov).max() < 0.05
    # channel 0 has the shortest length scale: neighbours decorrelate faster than in the last channel
    assert cov[0, 0, 5] < cov[-1, 0, 5]


def test_generator_shares_latent_across_persons_and_applies_gp():
    g = Generator(ModelConfig(persons=2, num_classes=1, embed_dim=40, num_heads=4, depth=1))
    assert g.gp_factors.shape == (120, 60, 60)


@pytest.mark.parametrize("bad, message", [
    ({"model": {"persons": 0}}, "model.persons"),
    ({"model": {"embed_dim": 201}}, "embed_dim"),
    ({"model": {"colour": 3}}, "unknown key"),
    ({"train": {"lr_g": "fast"}}, "train.lr_g"),
    ({"train": {"betas": [0.0, 1.5]}}, "betas"),
    ({"model": {"out_normalize": "quaternion"}}, "out_normalize"),
    ({"trian": {}}, "unknown top-level"),
])
def test_bad_configs_name_the_key(bad, message):
    with pytest.raises(ConfigError, match=message):
        from_dict(bad)


def test_missing_config_lists_packaged_ones():
    with pytest.raises(ConfigError, match="ntu120_2p"):
        load_config("no_such_config")


def test_optimised_graph_conv_equals_straightforward():
    from actformer.bench import straightforward_discriminator
    cfg = ModelConfig(persons=2, num_classes=3)
    torch.manual_seed(0)
    fast = Discriminator(cfg).eval()
    slow = straightforward_discriminator(cfg).eval()
    slow.load_state_dict(fast.state_dict())
    assert any(layer.use_bmm for layer in fast.layers) and not all(layer.use_bmm for layer in fast.layers)
    x, y = torch.randn(3, 6, 25, 60), torch.tensor([0, 1, 2])
    assert torch.allclose(fast(x, y), slow(x, y), atol=1e-5)


def test_optimised_generator_equals_straightforward():
    # the I-Former's matmul attention and the T-Former's fused kernel against fused attention everywhere
    from actformer.bench import straightforward_generator
    cfg = ModelConfig(persons=3, num_classes=3)
    torch.manual_seed(0)
    fast = Generator(cfg).eval()
    slow = straightforward_generator(cfg).eval()
    slow.load_state_dict(fast.state_dict())
    y, z = torch.tensor([0, 1, 2]), torch.randn(3, cfg.latent_size, cfg.frames)
    assert torch.allclose(fast(y, z), slow(y, z), atol=1e-5)


def test_final_conv_matmul_is_finite_under_bf16():
    # oneDNN's bf16 Conv2d returned non-finite values for this shape at batch >= 32
    torch.manual_seed(0)
    d = Discriminator(ModelConfig(persons=2, num_classes=3)).eval()
    h = torch.randn(64, 5, 256, 7)
    ref = d.final_conv(h.permute(0, 2, 3, 1)).flatten(2).transpose(1, 2)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = d._final_conv(h).float()
    assert torch.isfinite(out).all()
    assert (out - ref).abs().max() < 0.02 * ref.abs().max()


def test_fk_matrix_form_equals_the_joint_chain():
    from actformer.skeleton import fk  # numpy: the joint-by-joint chain; torch: one matrix product
    rng = np.random.default_rng(3)
    canon = rng.standard_normal((4, 7, 25, 3)).astype(np.float32)
    lengths = rng.uniform(0.05, 0.5, 25).astype(np.float32)
    np.testing.assert_allclose(fk(torch.from_numpy(canon), lengths).numpy(), fk(canon, lengths), atol=1e-5)
