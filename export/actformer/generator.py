"""ActFormer generator (Xu, Song et al., ICCV 2023).

Tokens: one per person per frame, plus a class token prepended in time -> (T+1, P) tokens.
Blocks alternate an I-Former (attention among the P persons of one frame) and a T-Former
(attention among the T+1 frames of one person). Output: per token a 25x3 skeleton in the
canonical form (root position + unit limb vectors).
"""

import torch
import torch.nn as nn
import torch.nn.functional as F

from .config import ModelConfig
from .gp import apply_gp, gp_sqrt_factors
from .layers import paper_init_, spectral_norm


def _linear(d_in, d_out, sn, bias=True):
    return spectral_norm(nn.Linear(d_in, d_out, bias=bias), enabled=sn)


class Attention(nn.Module):
    def __init__(self, dim, num_heads, sn):
        super().__init__()
        self.num_heads = num_heads
        self.scale = (dim // num_heads) ** -0.5
        self.qkv = _linear(dim, 3 * dim, sn)
        self.proj = _linear(dim, dim, sn)

    def forward(self, x):  # (N, L, D): attention along L
        n, length, d = x.shape
        qkv = self.qkv(x).view(n, length, 3, self.num_heads, d // self.num_heads).permute(2, 0, 3, 1, 4)
        # fp32 even under bf16 autocast: PyTorch's CPU flash kernel is 3-6x slower in bf16 for
        # these short sequences (61 frames). For the I-Former's few persons plain matmuls are 2x
        # faster than the flash kernel, whose cost is per sequence (same maths).
        with torch.autocast(x.device.type, enabled=False):
            q, k, v = qkv.float().unbind(0)
            if torch.onnx.is_in_onnx_export() or length <= 8:  # export: plain ops, no SDPA subgraph
                y = (q @ k.transpose(-2, -1) * self.scale).softmax(-1) @ v
            else:
                y = F.scaled_dot_product_attention(q, k, v)
        return self.proj(y.transpose(1, 2).reshape(n, length, d))


class Block(nn.Module):
    """Pre-norm Transformer block (ViT style): LayerNorm eps 1e-6, MLP ratio 2, GELU."""

    def __init__(self, dim, num_heads, mlp_ratio, sn):
        super().__init__()
        hidden = int(dim * mlp_ratio)
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = Attention(dim, num_heads, sn)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.fc1 = _linear(dim, hidden, sn)
        self.fc2 = _linear(hidden, dim, sn)

    def forward(self, x):
        x = x + self.attn(self.norm1(x))
        return x + self.fc2(F.gelu(self.fc1(self.norm2(x))))


def normalize_skeleton(out):
    """(..., 25, 3): joint 0 stays the root position; joints 1..24 become unit limb vectors."""
    limbs = torch.tanh(out[..., 1:, :])
    limbs = limbs / (limbs.norm(dim=-1, keepdim=True) + 1e-4)
    return torch.cat([out[..., :1, :], limbs], dim=-2)


class Generator(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        d, p, t = cfg.embed_dim, cfg.persons, cfg.frames
        sn = cfg.spectral_norm_g
        self.register_buffer("gp_factors", torch.from_numpy(gp_sqrt_factors(cfg.latent_size, t, cfg.gp_scale)), persistent=False)
        self.input_proj = _linear(cfg.latent_size, d, sn)
        self.class_embed = nn.Embedding(cfg.num_classes, d)
        nn.init.orthogonal_(self.class_embed.weight)
        self.pos_embed = nn.Parameter(self._init_pos_embed(t + 1, p, d, paper=cfg.init == "paper"))
        blocks = []
        for _ in range(cfg.depth):
            if p > 1:  # single-person data has no interaction to model
                blocks.append(Block(d, cfg.num_heads, cfg.mlp_ratio, sn))
            blocks.append(Block(d, cfg.num_heads, cfg.mlp_ratio, sn))
        self.blocks = nn.ModuleList(blocks)
        self.block_kinds = (["I", "T"] if p > 1 else ["T"]) * cfg.depth
        # The official code spectrally normalises this LayerNorm: its gain vector is divided by its
        # norm, so the head starts with small pre-tanh activations (std ~0.05 instead of ~0.65).
        self.norm = spectral_norm(nn.LayerNorm(d, eps=1e-6), enabled=sn and cfg.g_final_norm_sn)
        out_dim = 3 * cfg.num_joints
        self.output_proj = _linear(d, out_dim, sn)
        if cfg.init == "paper":
            paper_init_(self)
        else:
            self.apply(self._init_weights)

    @staticmethod
    def _init_pos_embed(length, persons, dim, paper=True):
        # First half of the channels encodes time (shared by persons), second half the person.
        half = dim // 2
        if paper:  # truncated normal, std 0.02, as the official code
            temporal = nn.init.trunc_normal_(torch.empty(length, 1, half), std=0.02)
            person = nn.init.trunc_normal_(torch.empty(1, persons, dim - half), std=0.02)
        else:
            temporal = torch.randn(length, 1, half) * 0.02
            person = torch.randn(1, persons, dim - half) * 0.02
        return torch.cat([temporal.expand(length, persons, half), person.expand(length, persons, dim - half)], -1).clone()

    @staticmethod
    def _init_weights(m):  # init: torch (this project's first choice)
        if isinstance(m, nn.Linear):
            nn.init.trunc_normal_(m.weight, std=0.02)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.LayerNorm):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)

    def forward(self, class_id, noise):
        """class_id int64 [B], noise i.i.d. N(0,1) [B, Z, T] -> canonical motion [B, P, T, 25, 3]."""
        cfg = self.cfg
        b, p, t, d = noise.shape[0], cfg.persons, cfg.frames, cfg.embed_dim
        z = apply_gp(self.gp_factors, noise)                        # [B, T, Z]
        frames = self.input_proj(z)                                  # [B, T, D], one latent for all persons
        cls = self.class_embed(class_id).unsqueeze(1)                # [B, 1, D]
        x = torch.cat([cls, frames], 1).unsqueeze(1).expand(b, p, t + 1, d)
        x = x + self.pos_embed.transpose(0, 1)                       # [B, P, T+1, D]
        for kind, block in zip(self.block_kinds, self.blocks):
            if kind == "I":  # persons attend to each other within a frame
                y = x.transpose(1, 2).reshape(b * (t + 1), p, d)
                x = block(y).view(b, t + 1, p, d).transpose(1, 2)
            else:            # each person's frames attend over time
                x = block(x.reshape(b * p, t + 1, d)).view(b, p, t + 1, d)
        out = self.output_proj(self.norm(x[:, :, 1:]))                # class token dropped
        out = out.view(b, p, t, cfg.num_joints, 3)
        return normalize_skeleton(out) if cfg.out_normalize == "skeleton" else out


def motion_to_channels(motion):
    """[B, P, T, V, 3] -> [B, P*3, V, T] (the feeder's and the discriminator's layout)."""
    b, p, t, v, c = motion.shape
    return motion.permute(0, 1, 4, 3, 2).reshape(b, p * c, v, t)


def channels_to_motion(x, persons):
    b, pc, v, t = x.shape
    return x.view(b, persons, pc // persons, v, t).permute(0, 1, 4, 3, 2)
