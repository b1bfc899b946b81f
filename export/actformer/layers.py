"""Spectral normalisation that also covers grouped (per-node) weights, and its folding for export."""
import torch
import torch.nn as nn
import torch.nn.functional as F
from torch.nn.utils import parametrize


class SpectralNorm(nn.Module):
    """W / sigma(W), one power iteration per training forward (Miyato et al. 2018).

    groups > 1 treats the weight as `groups` independent matrices stacked on dim 0 and normalises
    each by its own sigma (the per-joint option for the discriminator's unshared graph convs).
    groups = 1 on a grouped conv's weight normalises all joints' blocks stacked as one matrix
    [V*K*C_out, C_in*kt], as the official code does: one sigma per layer, blocks below 1.
    """

    def __init__(self, weight: torch.Tensor, groups: int = 1, eps: float = 1e-12):
        super().__init__()
        self.groups, self.eps = groups, eps
        rows = weight.shape[0] // groups
        self.register_buffer("u", torch.empty(groups, rows))
        self.register_buffer("v", torch.empty(groups, weight.numel() // weight.shape[0]))
        self.reset(weight)

    @torch.no_grad()
    def reset(self, weight, power_iterations=0):
        """Fresh singular-vector estimates for `weight` (after it is re-initialised). With a random
        u alone, sigma = u^T W v can be far below the true sigma until training has run a few
        forwards (for a LayerNorm gain vector ~sqrt(dim) too small), and everything read in eval
        mode before that (the EMA generator's first state) would be scaled up: `power_iterations`
        refines u, v here."""
        mat = weight.detach().float().reshape(self.groups, self.u.shape[1], -1)
        u = F.normalize(torch.randn(self.u.shape, generator=torch.Generator().manual_seed(0)), dim=1, eps=self.eps)
        for _ in range(power_iterations):
            u, _ = self._power_step(mat, u)
        self.u.copy_(u)
        self.v.copy_(self._right(mat, u))

    def _right(self, mat, u):
        return F.normalize(torch.bmm(mat.transpose(1, 2), u.unsqueeze(2)).squeeze(2), dim=1, eps=self.eps)

    def _power_step(self, mat, u):
        """One power iteration: v = W^T u / |.|, u = W v / |.| -> (u, v)."""
        v = self._right(mat, u)
        return F.normalize(torch.bmm(mat, v.unsqueeze(2)).squeeze(2), dim=1, eps=self.eps), v

    def forward(self, weight):
        # fp32 always: under bf16 autocast the power iteration and sigma would lose too much
        with torch.autocast(weight.device.type, enabled=False):
            return self._normalise(weight.float()).to(weight.dtype)

    def _normalise(self, weight):
        mat = weight.reshape(self.groups, self.u.shape[1], -1)
        if self.training:
            with torch.no_grad():
                u, v = self._power_step(mat.detach().float(), self.u)
                self.u.copy_(u)
                self.v.copy_(v)
        # clones: u, v change in place at the next forward, autograd must keep these
        sigma = torch.einsum("gr,grc,gc->g", self.u.clone(), mat, self.v.clone())
        return (mat / sigma[:, None, None]).reshape(weight.shape)


def spectral_norm(module: nn.Module, groups: int = 1, enabled: bool = True):
    if enabled:
        parametrize.register_parametrization(module, "weight", SpectralNorm(module.weight, groups))
    return module


def raw_weight(module: nn.Module):
    """The trained tensor behind module.weight (the parametrisation's original when normalised)."""
    if parametrize.is_parametrized(module, "weight"):
        return module.parametrizations.weight.original
    return module.weight


@torch.no_grad()
def paper_init_(model: nn.Module):
    """The official ActFormer initialisation (its weights_init): conv and linear weights N(0, 0.02),
    biases 0, LayerNorm gains N(1, 0.02). Embeddings are left to their modules (orthogonal)."""
    for m in model.modules():
        if isinstance(m, (nn.Linear, nn.Conv1d, nn.Conv2d)):
            raw_weight(m).normal_(0.0, 0.02)
        elif isinstance(m, nn.LayerNorm):
            raw_weight(m).normal_(1.0, 0.02)
        else:
            continue
        if m.bias is not None:
            m.bias.zero_()
        if parametrize.is_parametrized(m, "weight"):
            m.parametrizations.weight[0].reset(raw_weight(m), power_iterations=20)
    return model


@torch.no_grad()
def reconverge_spectral_norms(model: nn.Module, power_iterations: int):
    """Re-estimate every spectral norm's singular vectors from its current raw weight, e.g. after
    loading weights whose u/v were left behind (another form, or a widened input)."""
    for m in model.modules():
        if parametrize.is_parametrized(m, "weight") and isinstance(m.parametrizations.weight[0], SpectralNorm):
            m.parametrizations.weight[0].reset(raw_weight(m), power_iterations=power_iterations)
    return model


def fold_spectral_norm(model: nn.Module):
    """Replace every parametrised weight by its current normalised value (for export/inference)."""
    for m in model.modules():
        if parametrize.is_parametrized(m, "weight"):
            parametrize.remove_parametrizations(m, "weight", leave_parametrized=True)
    return model
