"""Gaussian-process latent prior: per channel c a GP over time with covariance
exp(-(|i-j| / s_c)^2), s_c = scale * (c+1) / Z. Samples are L_c @ eps with precomputed
square-root factors L_c (eigendecomposition: the kernel is numerically singular, so Cholesky fails)."""
import numpy as np
import torch


def gp_covariance(latent_size, frames, scale=100.0):
    """(Z, T, T) float64 covariance matrices."""
    t = np.arange(frames, dtype=np.float64)
    d = np.abs(t[:, None] - t[None, :])
    s = scale * (np.arange(latent_size, dtype=np.float64) + 1) / latent_size
    return np.exp(-(d[None] / s[:, None, None]) ** 2)


def gp_sqrt_factors(latent_size, frames, scale=100.0):
    """(Z, T, T) float32 L with L @ L.T == covariance (negative eigenvalues clipped to 0)."""
    cov = gp_covariance(latent_size, frames, scale)
    w, v = np.linalg.eigh(cov)
    factors = v * np.sqrt(np.clip(w, 0, None))[:, None, :]
    return factors.astype(np.float32)


def apply_gp(factors: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
    """i.i.d. noise [B, Z, T] -> GP latent [B, T, Z] (time-major, one token per frame)."""
    # a batched matmul over channels ([Z, B, T] @ [Z, T, T]) rather than an einsum: the same sums,
    # and in ONNX one MatMul (onnxruntime's Einsum costs ~2 ms per run in WASM)
    return torch.matmul(noise.transpose(0, 1), factors.transpose(1, 2)).permute(1, 2, 0)
