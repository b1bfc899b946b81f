"""GCN discriminator of ActFormer: unshared (per-joint) graph convolutions, graph pooling by
maximal-independent-set coarsening (25 -> 11 -> 5 joints), projection conditioning on the class.

By default it computes what the official code computes (checked with mapped weights): one spectral
norm per graph-conv layer over all joints' weights, motion flow x[t] - x[t-1], the final conv
padded in time so that it covers the last frames, N(0, 0.02) initialisation."""
import torch
import torch.nn as nn
import torch.nn.functional as F

from .config import ModelConfig
from .graph import hop_kernel, ntu_pyramid
from .layers import paper_init_, raw_weight, spectral_norm


class NodeGraphConv(nn.Module):
    """For each input joint v a temporal conv with its own weights producing out_ch x K maps;
    output joint w sums the k-th map of every joint v that is k hops away (kernel A[k, w, v]).

    Layout [N, V, C, T] in and [N, W, C, T] out: the grouped conv reads it as a view and the hop
    aggregation is one matmul, so no activation is permuted between layers."""

    def __init__(self, in_ch, out_ch, kernel, kt, stride, pad, bias, sn, sn_per_joint=False):
        super().__init__()
        self.num_hops, self.out_nodes, self.in_nodes = kernel.shape
        self.out_ch = out_ch
        self.conv = nn.Conv1d(self.in_nodes * in_ch, self.in_nodes * self.num_hops * out_ch, kt,
                              stride=stride, padding=pad, groups=self.in_nodes, bias=bias)
        # one sigma for the whole layer (all joints' blocks stacked), or one per joint
        spectral_norm(self.conv, groups=self.in_nodes if sn_per_joint else 1, enabled=sn)
        # A[k, w, v] -> [W, V*K] matching the conv's output channel order (v, k, c)
        flat = torch.as_tensor(kernel).permute(1, 2, 0).reshape(self.out_nodes, self.in_nodes * self.num_hops)
        self.register_buffer("A", flat.contiguous(), persistent=False)
        # Few joints, many channels: a batched matmul over unfolded time windows beats oneDNN's
        # grouped conv (3x faster fwd+bwd in bf16 for 5 joints x 128 -> 256 channels). Same maths.
        self.use_bmm = self.in_nodes <= 5

    def _forward_bmm(self, x):
        n, v, c, t = x.shape
        conv = self.conv
        kt, stride, pad = conv.kernel_size[0], conv.stride[0], conv.padding[0]
        cols = F.pad(x, (pad, pad)).unfold(3, kt, stride)           # [N, V, C, T', kt]
        tq = cols.shape[3]
        cols = cols.permute(1, 2, 4, 0, 3).reshape(v, c * kt, n * tq)
        h = torch.bmm(conv.weight.view(v, -1, c * kt), cols)        # [V, K*C', N*T'] per-joint weights
        if conv.bias is not None:
            h = h + conv.bias.view(v, -1, 1)
        y = torch.matmul(self.A.to(h.dtype), h.view(v * self.num_hops, -1))  # [W, C'*N*T']
        return y.view(self.out_nodes, self.out_ch, n, tq).permute(2, 0, 1, 3)

    def forward(self, x):  # [N, V, C, T]
        if self.use_bmm:
            return self._forward_bmm(x)
        n, v, c, t = x.shape
        h = self.conv(x.reshape(n, v * c, t))                       # [N, V*K*C', T']
        h = h.view(n, v * self.num_hops, self.out_ch * h.shape[-1])  # [N, V*K, C'*T']
        y = torch.matmul(self.A.to(h.dtype), h)                     # [N, W, C'*T']
        return y.view(n, self.out_nodes, self.out_ch, -1)


def widen_for_pair_features(state, persons):
    """A discriminator state dict without pair features -> one for model.d_pair_features that
    computes the same function: the first layer reads [positions, pair offsets, their flows] per
    joint instead of [positions, flows], and its weights for the new channels start at zero (zero
    columns leave each spectral norm's sigma as it was). So a fine-tune can add the pair features
    to a trained discriminator without a jump in what it says."""
    key = next(k for k in ("layers.0.conv.parametrizations.weight.original", "layers.0.conv.weight") if k in state)
    w = state[key]
    c = 3 * persons
    if w.shape[1] != 2 * c:
        raise ValueError(f"{key}: {w.shape[1]} input channels per joint, expected {2 * c} (positions and flow "
                         f"of {persons} persons, no pair features)")
    wide = w.new_zeros(w.shape[0], 4 * c, *w.shape[2:])
    wide[:, :c] = w[:, :c]              # positions
    wide[:, 2 * c:3 * c] = w[:, c:]     # their flow
    return {**state, key: wide}


class Discriminator(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        sn, per_joint = cfg.spectral_norm_d, cfg.d_spectral_norm == "joint"
        (adj0, _), (adj1, kept1), (adj2, kept2) = ntu_pyramid(3)
        in_ch = 2 * 3 * cfg.persons  # positions + motion flow, all persons per joint
        if cfg.d_pair_features:
            in_ch *= 2               # + each person's offset to the partner, and its flow
        self.layers = nn.ModuleList([
            NodeGraphConv(in_ch, 32, hop_kernel(adj0, list(range(25))), 5, 1, 2, True, sn, per_joint),
            NodeGraphConv(32, 64, hop_kernel(adj0, kept1), 4, 2, 1, False, sn, per_joint),     # 25 -> 11
            NodeGraphConv(64, 128, hop_kernel(adj1, kept2), 4, 2, 1, False, sn, per_joint),    # 11 -> 5
            NodeGraphConv(128, 256, hop_kernel(adj2, list(range(len(adj2)))), 4, 2, 1, False, sn, per_joint),
        ])
        # [B, C, T, V] layout: 4 frames x all 5 joints, stride 2 in time, padded by d_final_pad frames
        # (1: 3 windows over the 7 steps left at T = 60, so the clip's last frames are judged too)
        self.final_conv = spectral_norm(nn.Conv2d(256, 512, (4, len(adj2)), stride=2, padding=(cfg.d_final_pad, 0)), enabled=sn)
        self.linear = spectral_norm(nn.Linear(512, 1), enabled=sn)
        self.class_embed = spectral_norm(nn.Embedding(cfg.num_classes, 512), enabled=sn)
        if cfg.init == "paper":
            paper_init_(self)
            nn.init.orthogonal_(raw_weight(self.class_embed))
            if sn:
                self.class_embed.parametrizations.weight[0].reset(raw_weight(self.class_embed), power_iterations=20)

    def motion_flow(self, x):
        """Frame differences of [..., T]: backward (x[t] - x[t-1], zero first frame, the paper's code)
        or forward (x[t+1] - x[t], zero last frame)."""
        zero = torch.zeros_like(x[..., :1])
        if self.cfg.d_flow == "backward":
            return torch.cat([zero, x[..., 1:] - x[..., :-1]], -1)
        return torch.cat([x[..., 1:] - x[..., :-1], zero], -1)

    def pair_features(self, x):
        """[B, P*3, 25, T] -> [B, P*3, 25, T]: each person's root offset to the mean of the other
        persons' roots, the same at every joint (slot 0 of the canonical form holds the roots)."""
        b, _, v, t = x.shape
        p = self.cfg.persons
        roots = x.view(b, p, 3, v, t)[:, :, :, 0]                    # [B, P, 3, T]
        others = (roots.sum(1, keepdim=True) - roots) / (p - 1)
        return (others - roots).reshape(b, p * 3, 1, t).expand(b, p * 3, v, t)

    def forward(self, x, class_id):
        """x: canonical motion [B, P*3, 25, T]; class_id [B] -> realness logits [B]."""
        if self.cfg.d_pair_features:
            x = torch.cat([x, self.pair_features(x)], 1)
        x = x.permute(0, 2, 1, 3)                                   # [B, V, C, T]
        h = torch.cat([x, self.motion_flow(x)], 2)
        for layer in self.layers:
            h = F.leaky_relu(layer(h), 0.2)
        h = F.leaky_relu(self._final_conv(h), 0.2).sum(dim=1)      # sum over time (and space)
        return self.linear(h).squeeze(1) + (self.class_embed(class_id) * h).sum(1)

    def _final_conv(self, h):
        """The Conv2d over (all 5 joints x 4 frames), stride 2 in time, as one matmul over unfolded
        time windows: [B, V, C, T] -> [B, T', 512]. Same maths as self.final_conv on [B, C, T, V];
        oneDNN's Conv2d for this shape took ~0.4 s of a 2 s cycle (fp32 fwd+bwd; its bf16 kernel
        returned non-finite values at batch >= 32), the matmul is ~20x faster."""
        conv = self.final_conv
        (kt, kv), (st, _), (pt, _) = conv.kernel_size, conv.stride, conv.padding
        b, v, c, _ = h.shape
        assert kv == v, "the final conv spans all joints"
        cols = F.pad(h, (pt, pt)).unfold(3, kt, st)                                  # [B, V, C, T', kt]
        cols = cols.permute(0, 3, 2, 4, 1).reshape(b, cols.shape[3], c * kt * v)  # (c, kt, v) like the weight
        return F.linear(cols, conv.weight.view(conv.out_channels, -1), conv.bias)
