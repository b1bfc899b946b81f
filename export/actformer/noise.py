"""Seeded noise shared bit-for-bit with the browser (src/noise.ts); spec in docs/contract.md.

mulberry32 integer stream -> uniforms in (0, 1) -> Box-Muller normals (float64 maths, float32 out).
"""
import math

import numpy as np

_M32 = 0xFFFFFFFF


def _imul32(a, b):
    return (a * b) & _M32


def mulberry32(seed):
    """Generator of uint32 values, identical to the TypeScript implementation."""
    if not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) <= _M32:
        raise ValueError(f"seed must be an integer in [0, 2^32-1], got {seed!r}")
    a = int(seed)
    while True:
        a = (a + 0x6D2B79F5) & _M32
        t = _imul32(a ^ (a >> 15), a | 1)
        t = t ^ ((t + _imul32(t ^ (t >> 7), t | 61)) & _M32)
        yield (t ^ (t >> 14)) & _M32


def normals(seed, count):
    """`count` standard normal deviates (float32) for one seed."""
    stream = mulberry32(seed)
    out = np.empty(count + (count & 1), dtype=np.float64)
    two_pi = 2.0 * math.pi
    for i in range(0, len(out), 2):
        u1 = (next(stream) + 0.5) / 4294967296.0
        u2 = (next(stream) + 0.5) / 4294967296.0
        r = math.sqrt(-2.0 * math.log(u1))
        out[i] = r * math.cos(two_pi * u2)
        out[i + 1] = r * math.sin(two_pi * u2)
    return out[:count].astype(np.float32)


def seeded_noise(seed, batch, latent_size, frames):
    """Noise tensor [batch, Z, T] for sample seeds seed, seed+1, ... (mod 2^32)."""
    return np.stack([
        normals((int(seed) + b) & _M32, latent_size * frames).reshape(latent_size, frames)
        for b in range(batch)
    ])
