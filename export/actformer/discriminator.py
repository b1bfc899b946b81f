"""GCN discriminator of ActFormer: unshared (per-joint) graph convolutions, graph pooling by
maximal-independent-set coarsening (25 -> 11 -> 5 joints), projection conditioning on the class."""
import torch
import torch.nn as nn
import torch.nn.functional as F

from .config import ModelConfig
from .graph import hop_kernel, ntu_pyramid
from .layers import spectral_norm


class NodeGraphConv(nn.Module):
    """For each input joint v a temporal conv with its own weights producing out_ch x K maps;
    output joint w sums the k-th map of every joint v that is k hops away (kernel A[k, w, v])."""

    def __init__(self, in_ch, out_ch, kernel, kt, stride, pad, bias, sn):
        super().__init__()
        self.num_hops, self.out_nodes, self.in_nodes = kernel.shape
        self.out_ch = out_ch
        self.conv = nn.Conv1d(self.in_nodes * in_ch, self.in_nodes * self.num_hops * out_ch, kt,
                              stride=stride, padding=pad, groups=self.in_nodes, bias=bias)
        spectral_norm(self.conv, groups=self.in_nodes, enabled=sn)  # sigma per joint
        self.register_buffer("A", torch.as_tensor(kernel), persistent=False)

    def forward(self, x):  # [N, C, T, V]
        n, c, t, v = x.shape
        h = self.conv(x.permute(0, 3, 1, 2).reshape(n, v * c, t))
        h = h.view(n, v, self.num_hops, self.out_ch, h.shape[-1])
        return torch.einsum("nvkct,kwv->nctw", h, self.A.to(h.dtype))


class Discriminator(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        sn = cfg.spectral_norm_d
        (adj0, _), (adj1, kept1), (adj2, kept2) = ntu_pyramid(3)
        in_ch = 2 * 3 * cfg.persons  # positions + motion flow, all persons per joint
        self.layers = nn.ModuleList([
            NodeGraphConv(in_ch, 32, hop_kernel(adj0, list(range(25))), 5, 1, 2, True, sn),
            NodeGraphConv(32, 64, hop_kernel(adj0, kept1), 4, 2, 1, False, sn),     # 25 -> 11
            NodeGraphConv(64, 128, hop_kernel(adj1, kept2), 4, 2, 1, False, sn),    # 11 -> 5
            NodeGraphConv(128, 256, hop_kernel(adj2, list(range(len(adj2)))), 4, 2, 1, False, sn),
        ])
        self.final_conv = spectral_norm(nn.Conv2d(256, 512, (4, len(adj2)), stride=2), enabled=sn)
        self.linear = spectral_norm(nn.Linear(512, 1), enabled=sn)
        self.class_embed = spectral_norm(nn.Embedding(cfg.num_classes, 512), enabled=sn)

    def forward(self, x, class_id):
        """x: canonical motion [B, P*3, 25, T]; class_id [B] -> realness logits [B]."""
        x = x.permute(0, 1, 3, 2)                                   # [B, C, T, V]
        flow = torch.cat([x[:, :, 1:] - x[:, :, :-1], torch.zeros_like(x[:, :, :1])], 2)
        h = torch.cat([x, flow], 1)
        for layer in self.layers:
            h = F.leaky_relu(layer(h), 0.2)
        # fp32: oneDNN's bf16 Conv2d returns non-finite values for this shape at batch >= 32 (CPU)
        with torch.autocast(h.device.type, enabled=False):
            h = F.leaky_relu(self.final_conv(h.float()), 0.2).sum(dim=(2, 3))  # sum over time and space
        return self.linear(h).squeeze(1) + (self.class_embed(class_id) * h).sum(1)
