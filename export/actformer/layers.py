"""Spectral normalisation that also covers grouped (per-node) weights, and its folding for export."""
import torch
import torch.nn as nn
import torch.nn.functional as F
from torch.nn.utils import parametrize


class SpectralNorm(nn.Module):
    """W / sigma(W), one power iteration per training forward (Miyato et al. 2018).

    groups > 1 treats the weight as `groups` independent matrices stacked on dim 0 and normalises
    each by its own sigma: the discriminator's unshared per-joint convolutions are one grouped conv.
    """

    def __init__(self, weight: torch.Tensor, groups: int = 1, eps: float = 1e-12):
        super().__init__()
        self.groups, self.eps = groups, eps
        rows = weight.shape[0] // groups
        mat = weight.detach().reshape(groups, rows, -1)
        u = F.normalize(torch.randn(groups, rows, generator=torch.Generator().manual_seed(0)), dim=1, eps=eps)
        v = F.normalize(torch.bmm(mat.transpose(1, 2), u.unsqueeze(2)).squeeze(2), dim=1, eps=eps)
        self.register_buffer("u", u)
        self.register_buffer("v", v)

    def forward(self, weight):
        # fp32 always: under bf16 autocast the power iteration and sigma would lose too much
        with torch.autocast(weight.device.type, enabled=False):
            return self._normalise(weight.float()).to(weight.dtype)

    def _normalise(self, weight):
        mat = weight.reshape(self.groups, self.u.shape[1], -1)
        if self.training:
            with torch.no_grad():
                wd = mat.detach().float()
                v = F.normalize(torch.bmm(wd.transpose(1, 2), self.u.unsqueeze(2)).squeeze(2), dim=1, eps=self.eps)
                u = F.normalize(torch.bmm(wd, v.unsqueeze(2)).squeeze(2), dim=1, eps=self.eps)
                self.u.copy_(u)
                self.v.copy_(v)
        # clones: u, v change in place at the next forward, autograd must keep these
        sigma = torch.einsum("gr,grc,gc->g", self.u.clone(), mat, self.v.clone())
        return (mat / sigma[:, None, None]).reshape(weight.shape)


def spectral_norm(module: nn.Module, groups: int = 1, enabled: bool = True):
    if enabled:
        parametrize.register_parametrization(module, "weight", SpectralNorm(module.weight, groups))
    return module


def fold_spectral_norm(model: nn.Module):
    """Replace every parametrised weight by its current normalised value (for export/inference)."""
    for m in model.modules():
        if parametrize.is_parametrized(m, "weight"):
            parametrize.remove_parametrizations(m, "weight", leave_parametrized=True)
    return model
