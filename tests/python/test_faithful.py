"""The networks compute what the official ActFormer code computes (issue 11): whole-layer spectral
norm in the discriminator, backward motion flow, a padded final conv, the spectrally normalised
final LayerNorm of the generator, the official initialisation. The legacy networks stay available
as an option and load the checkpoints written before."""
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from actformer.config import LEGACY_NETWORKS, ConfigError, ModelConfig, from_checkpoint_dict, load_config, to_dict
from actformer.config import legacy_networks as legacy
from actformer.discriminator import Discriminator
from actformer.generator import Generator
from actformer.layers import SpectralNorm, raw_weight

REPO = Path(__file__).resolve().parents[2]


@torch.no_grad()
def converge_power_iteration(model, iters=300):
    """Run every spectral norm's power iteration until its singular vectors have converged."""
    for m in model.modules():
        for name, plist in getattr(m, "parametrizations", {}).items():
            for p in plist:
                if isinstance(p, SpectralNorm):
                    p.train()
                    for _ in range(iters):
                        p(plist.original)
    return model.eval()


def graph_conv_blocks(layer):
    """Effective weight of a NodeGraphConv: stacked [V*K*C', C*kt] and per joint [V, K*C', C*kt]."""
    w = layer.conv.weight
    v = layer.in_nodes
    return w.reshape(w.shape[0], -1), w.reshape(v, w.shape[0] // v, -1)


def test_final_conv_yields_three_windows_at_60_frames():
    h = torch.randn(2, 5, 256, 7)  # what down3 leaves of 60 frames
    assert Discriminator(ModelConfig(persons=1, num_classes=2)).eval()._final_conv(h).shape == (2, 3, 512)
    assert Discriminator(legacy(ModelConfig(persons=1, num_classes=2))).eval()._final_conv(h).shape == (2, 2, 512)


def test_clip_end_reaches_the_discriminator():
    """Input gradient of the logit per frame: with the padded final conv the last 3 frames count
    about as much as the middle; without it they reach D only weakly."""
    def end_to_middle(cfg):
        torch.manual_seed(0)
        d = converge_power_iteration(Discriminator(cfg), 50)
        x = torch.randn(16, 3, 25, 60, requires_grad=True)
        d(x, torch.zeros(16, dtype=torch.long)).sum().backward()
        per_frame = x.grad.abs().mean(dim=(0, 1, 2))
        return (per_frame[-3:].mean() / per_frame[20:40].mean()).item()
    paper, old = end_to_middle(ModelConfig(persons=1, num_classes=1)), end_to_middle(legacy(ModelConfig(persons=1, num_classes=1)))
    assert paper > 0.2, paper          # measured 0.33 (the first 3 frames: 0.52)
    assert old < 0.25 * paper, (old, paper)  # measured 0.023


@pytest.mark.parametrize("flow,zero_at", [("backward", 0), ("forward", -1)])
def test_motion_flow_of_a_ramp_is_constant(flow, zero_at):
    d = Discriminator(ModelConfig(persons=1, num_classes=1, d_flow=flow))
    t = torch.arange(60, dtype=torch.float32)
    x = (0.5 * t + 2.0).expand(1, 25, 3, 60)
    m = d.motion_flow(x)
    assert torch.all(m[..., zero_at] == 0)
    rest = m[..., 1:] if zero_at == 0 else m[..., :-1]
    assert torch.allclose(rest, torch.full_like(rest, 0.5))


def test_whole_layer_spectral_norm():
    """Paper: each graph conv's stacked weight has operator norm 1, its per-joint blocks less.
    Legacy: every per-joint block has norm 1."""
    torch.manual_seed(0)
    d = converge_power_iteration(Discriminator(ModelConfig(persons=2, num_classes=3)))
    for layer in d.layers:
        stacked, blocks = graph_conv_blocks(layer)
        assert torch.linalg.matrix_norm(stacked, ord=2).item() == pytest.approx(1.0, abs=1e-3)
        per_joint = torch.linalg.matrix_norm(blocks, ord=2)
        assert per_joint.max().item() < 0.9
    for mod in (d.final_conv, d.linear, d.class_embed):
        w = mod.weight
        assert torch.linalg.matrix_norm(w.reshape(w.shape[0], -1), ord=2).item() == pytest.approx(1.0, abs=1e-3)
    torch.manual_seed(0)
    d_old = converge_power_iteration(Discriminator(legacy(ModelConfig(persons=2, num_classes=3))))
    for layer in d_old.layers:
        _, blocks = graph_conv_blocks(layer)
        assert torch.allclose(torch.linalg.matrix_norm(blocks, ord=2), torch.ones(layer.in_nodes), atol=1e-2)


def official_layout_discriminator(d: Discriminator, x, y):
    """An independent forward in the official code's layout ([N, C, V, T], the graph conv as a
    grouped Conv2d with channels (c, k) per joint and einsum 'kwv,nckvt->ncwt', the final conv with
    kernel (V, T) and time padding 1), from our raw weights with exact sigmas (SVD)."""
    def sn(w):
        return w / torch.linalg.matrix_norm(w.reshape(w.shape[0], -1), ord=2)
    n, c, v, t = x.shape
    x = torch.cat([x, torch.cat([torch.zeros_like(x[..., :1]), x[..., 1:] - x[..., :-1]], -1)], 1)
    for layer in d.layers:
        conv = layer.conv
        k, w_out, v_in, c_out = layer.num_hops, layer.out_nodes, layer.in_nodes, layer.out_ch
        w = sn(raw_weight(conv))                                     # ours: rows (v, k, c')
        w = w.view(v_in, k, c_out, -1, w.shape[-1]).permute(0, 2, 1, 3, 4).reshape(v_in * c_out * k, -1, 1, w.shape[-1])
        b = None if conv.bias is None else conv.bias.view(v_in, k, c_out).permute(0, 2, 1).reshape(-1)
        n_, c_in, _, t_in = x.shape
        h = F.conv2d(x.permute(0, 2, 1, 3).reshape(n_, v_in * c_in, 1, t_in), w, b,
                     stride=(1, conv.stride[0]), padding=(0, conv.padding[0]), groups=v_in)
        h = h.view(n_, v_in, c_out * k, -1).permute(0, 2, 1, 3).reshape(n_, c_out, k, v_in, -1)
        a = layer.A.view(w_out, v_in, k).permute(2, 0, 1)            # [K, W, V]
        x = F.leaky_relu(torch.einsum("kwv,nckvt->ncwt", a, h), 0.2)
    w4 = sn(raw_weight(d.final_conv)).permute(0, 1, 3, 2)           # kernel (V, T)
    x = F.leaky_relu(F.conv2d(x, w4, d.final_conv.bias, stride=(2, 2), padding=(0, 1)), 0.2).sum([2, 3])
    out = F.linear(x, sn(raw_weight(d.linear)), d.linear.bias).squeeze(1)
    return out + (sn(raw_weight(d.class_embed))[y] * x).sum(1)


def test_discriminator_matches_the_official_layout():
    torch.manual_seed(1)
    d = converge_power_iteration(Discriminator(ModelConfig(persons=2, num_classes=4)))
    for p in d.parameters():  # move off the init so biases and every weight matter
        p.data.add_(torch.randn_like(p) * 0.02)
    d = converge_power_iteration(d)
    x, y = torch.randn(5, 6, 25, 60) * 0.3, torch.tensor([0, 1, 2, 3, 1])
    with torch.no_grad():
        ours, ref = d(x, y), official_layout_discriminator(d, x, y)
    assert torch.allclose(ours, ref, rtol=1e-4, atol=1e-6 * ref.abs().max().item()), (ours, ref)


def test_ema_copy_of_a_fresh_generator_is_already_normalised():
    """The EMA generator starts from the eval-mode effective weights of a generator that has not
    run a training forward yet: its spectral norms must already be right there (a random u alone
    left the final LayerNorm's gain ~sqrt(dim) too large, and an early EMA's roots at tens of m)."""
    from actformer.checkpoint import effective_state
    torch.manual_seed(0)
    g = Generator(ModelConfig(persons=2, num_classes=3))
    eff = effective_state(g)
    assert eff["norm.weight"].norm().item() == pytest.approx(1.0, abs=1e-4)
    w = eff["output_proj.weight"]
    assert torch.linalg.matrix_norm(w, ord=2).item() == pytest.approx(1.0, abs=0.02)


def test_generator_final_layernorm_gain_has_unit_norm():
    torch.manual_seed(0)
    g = Generator(ModelConfig(persons=2, num_classes=3)).train()
    g(torch.tensor([0]), torch.randn(1, 120, 60))   # one power iteration: exact for a vector
    assert g.norm.weight.norm().item() == pytest.approx(1.0, abs=1e-5)
    assert Generator(legacy(ModelConfig(persons=2, num_classes=3))).norm.weight.norm().item() > 10


def pre_tanh_limbs(g, n=8):
    acts = {}
    g.output_proj.register_forward_hook(lambda m, i, o: acts.setdefault("out", o))
    with torch.no_grad():
        g(torch.zeros(n, dtype=torch.long), torch.randn(n, 120, 60))
    return acts["out"].view(n, g.cfg.persons, 60, 25, 3)[..., 1:, :]


def test_generator_starts_with_small_head_activations():
    """As in the official code (std 0.045): the spectrally normalised LayerNorm keeps the head's
    pre-tanh limb activations small at initialisation, none saturating; the legacy head saturates."""
    torch.manual_seed(0)
    paper = pre_tanh_limbs(Generator(ModelConfig(persons=2, num_classes=3)).train())
    torch.manual_seed(0)
    old = pre_tanh_limbs(Generator(legacy(ModelConfig(persons=2, num_classes=3))).train())
    assert paper.std().item() < 0.1 and (paper.abs() > 1.5).float().mean().item() == 0.0
    assert old.std().item() > 0.3


def test_paper_initialisation_statistics():
    torch.manual_seed(0)
    cfg = ModelConfig(persons=2, num_classes=26)
    for net in (Generator(cfg), Discriminator(cfg)):
        for name, m in net.named_modules():
            if isinstance(m, (torch.nn.Linear, torch.nn.Conv1d, torch.nn.Conv2d)):
                w = raw_weight(m)
                if w.numel() >= 2000:
                    assert w.std().item() == pytest.approx(0.02, rel=0.1), name
                    assert abs(w.mean().item()) < 0.002, name
                if m.bias is not None:
                    assert torch.all(m.bias == 0), name
            elif isinstance(m, torch.nn.LayerNorm):
                assert raw_weight(m).mean().item() == pytest.approx(1.0, abs=0.01), name
                assert raw_weight(m).std().item() == pytest.approx(0.02, rel=0.3), name
                assert torch.all(m.bias == 0), name
        e = raw_weight(net.class_embed)                          # [26, D]: orthonormal rows
        assert torch.allclose(e @ e.T, torch.eye(26), atol=1e-5)


def test_checkpoints_without_the_keys_load_as_legacy():
    stored = to_dict(load_config("cmu_2p"))
    for key in LEGACY_NETWORKS:
        del stored["model"][key]
    cfg = from_checkpoint_dict(stored)
    assert all(getattr(cfg.model, k) == v for k, v in LEGACY_NETWORKS.items())
    assert from_checkpoint_dict(to_dict(load_config("cmu_2p"))).model.d_spectral_norm == "layer"


def test_committed_snapshot_resumes_with_its_networks():
    from actformer.checkpoint import load_checkpoint
    ckpt = load_checkpoint(REPO / "checkpoints" / "cmu-2p.pt")
    cfg = from_checkpoint_dict(ckpt["config"])
    d, g = Discriminator(cfg.model), Generator(cfg.model)
    d.load_state_dict({k: v.float() for k, v in ckpt["D"].items()})   # strict: same modules, same shapes
    g.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in ckpt["G"].items()})


@pytest.mark.parametrize("key,value,message", [
    ("d_spectral_norm", "row", "model.d_spectral_norm"), ("d_flow", "central", "model.d_flow"),
    ("d_final_pad", 2, "model.d_final_pad"), ("init", "xavier", "model.init")])
def test_bad_network_options_name_the_key(key, value, message):
    from actformer.config import from_dict
    with pytest.raises(ConfigError, match=message):
        from_dict({"model": {key: value}})


def test_pair_features_give_the_discriminator_the_partner_offset():
    """Option beyond the paper (issue 13): every joint also carries each person's root offset to
    the partner; off by default, refused for one person, and the logit then reacts to the partners'
    distance even with per-person motion unchanged."""
    from actformer.config import from_dict
    assert ModelConfig().d_pair_features is False
    with pytest.raises(ConfigError, match="d_pair_features"):
        from_dict({"model": {"persons": 1, "d_pair_features": True}})
    cfg = ModelConfig(persons=2, num_classes=1, d_pair_features=True)
    torch.manual_seed(0)
    d = Discriminator(cfg).eval()
    assert d.layers[0].conv.in_channels == 25 * 2 * 3 * 2 * 2
    x = torch.randn(2, 6, 25, 60) * 0.1
    feats = d.pair_features(x)
    roots = x.view(2, 2, 3, 25, 60)[:, :, :, 0]
    assert torch.allclose(feats.view(2, 2, 3, 25, 60)[:, 0, :, 7], roots[:, 1] - roots[:, 0])
    assert torch.allclose(feats.view(2, 2, 3, 25, 60)[:, 1, :, 3], roots[:, 0] - roots[:, 1])
    apart = x.clone()
    apart[:, 3, 0] += 2.0                                    # person 2 two metres further along x
    with torch.no_grad():
        assert not torch.allclose(d(x, torch.zeros(2, dtype=torch.long)), d(apart, torch.zeros(2, dtype=torch.long)))


@pytest.mark.parametrize("gain", ["layer", "joint"])
def test_widening_for_pair_features_keeps_the_logits_for_either_spectral_norm(gain):
    """widen_for_pair_features: zero columns for the new inputs leave each sigma (per layer or per
    joint block) and so every logit as it was."""
    import dataclasses

    from actformer.discriminator import widen_for_pair_features
    from actformer.layers import reconverge_spectral_norms
    torch.manual_seed(0)
    cfg = ModelConfig(persons=2, num_classes=1, d_spectral_norm=gain)
    narrow, wide = Discriminator(cfg), Discriminator(dataclasses.replace(cfg, d_pair_features=True))
    sn_state = {k: v for k, v in wide.state_dict().items() if k.endswith((".u", ".v"))}
    weights = {k: v for k, v in narrow.state_dict().items() if not k.endswith((".u", ".v"))}
    wide.load_state_dict({**widen_for_pair_features(weights, 2), **sn_state})
    for d in (narrow, wide):
        reconverge_spectral_norms(d, power_iterations=300).eval()
    x, cls = torch.randn(3, 6, 25, 60) * 0.3, torch.zeros(3, dtype=torch.long)
    with torch.no_grad():
        assert torch.allclose(wide(x, cls), narrow(x, cls), atol=1e-6)
    with pytest.raises(ValueError, match="layers.0.conv"):
        widen_for_pair_features(wide.state_dict(), 2)      # already wide
