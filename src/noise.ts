/**
 * Seeded noise, bit-identical with Python `export/actformer/noise.py` (spec: docs/contract.md).
 *
 * mulberry32 uint32 stream -> uniforms in (0, 1) -> Box–Muller normals (float64 maths, float32 out).
 * Sample b of a batch started at seed s uses seed (s + b) mod 2^32.
 */

export const UINT32_MAX = 0xffffffff;
const TWO_32 = 4294967296;
const TWO_PI = 2 * Math.PI;

/** A mulberry32 generator: each call returns the next uint32 (as a non-negative number). */
export function mulberry32(seed: number): () => number {
  if (!isUint32(seed)) throw new RangeError(`seed must be an integer in [0, 2^32-1], got ${seed}`);
  let a = seed >>> 0;
  return () => {
    a = (a + 0x6d2b79f5) >>> 0;
    let t = Math.imul(a ^ (a >>> 15), a | 1) >>> 0;
    t = (t ^ ((t + Math.imul(t ^ (t >>> 7), t | 61)) >>> 0)) >>> 0;
    return (t ^ (t >>> 14)) >>> 0;
  };
}

/** The first `count` raw uint32 outputs of mulberry32(seed). */
export function uint32Stream(seed: number, count: number): number[] {
  const next = mulberry32(seed);
  return Array.from({ length: count }, next);
}

/**
 * `count` standard normal deviates for one seed, written into `out` at `offset` (float32).
 * Pairs: r = sqrt(-2 ln u1), n0 = r cos(2π u2), n1 = r sin(2π u2); an odd tail drops the sine.
 */
export function normalsInto(seed: number, count: number, out: Float32Array, offset = 0): Float32Array {
  const next = mulberry32(seed);
  for (let i = 0; i < count; i += 2) {
    const u1 = (next() + 0.5) / TWO_32;
    const u2 = (next() + 0.5) / TWO_32;
    const r = Math.sqrt(-2 * Math.log(u1));
    const phi = TWO_PI * u2;
    out[offset + i] = r * Math.cos(phi);
    if (i + 1 < count) out[offset + i + 1] = r * Math.sin(phi);
  }
  return out;
}

export function normals(seed: number, count: number): Float32Array {
  return normalsInto(seed, count, new Float32Array(count));
}

/** Noise tensor data [batch, Z, T] (row-major) for sample seeds seed, seed+1, ... (mod 2^32). */
export function seededNoise(seed: number, batch: number, latentSize: number, frames: number): Float32Array {
  const n = latentSize * frames;
  const out = new Float32Array(batch * n);
  for (let b = 0; b < batch; b++) normalsInto(sampleSeed(seed, b), n, out, b * n);
  return out;
}

/** Seed of sample b in a batch started at `seed`: (seed + b) mod 2^32. */
export function sampleSeed(seed: number, b: number): number {
  return (seed + b) % TWO_32;
}

export function isUint32(x: unknown): x is number {
  return typeof x === 'number' && Number.isInteger(x) && x >= 0 && x <= UINT32_MAX;
}

export type SeedParse =
  | { ok: true; seed: number; reduced: boolean; message?: string }
  | { ok: false; message: string };

/**
 * Parse a user-typed seed. Integers in [0, 2^32-1] pass as they are; other integers (negative or
 * too large, any size) are reduced modulo 2^32 with a message; anything else is rejected.
 */
export function parseSeed(input: string | number): SeedParse {
  const text = String(input).trim();
  if (!/^[+-]?\d+$/.test(text)) {
    return { ok: false, message: `Seed must be a whole number from 0 to ${UINT32_MAX}; "${truncate(text)}" is not.` };
  }
  const big = BigInt(text);
  const m = ((big % 4294967296n) + 4294967296n) % 4294967296n;
  const seed = Number(m);
  if (big === m) return { ok: true, seed, reduced: false };
  return {
    ok: true,
    seed,
    reduced: true,
    message: `Seed ${truncate(text)} is outside 0…${UINT32_MAX}; reduced modulo 2^32 to ${seed}.`,
  };
}

/** A fresh random uint32 seed (crypto-quality when available). */
export function randomSeed(): number {
  const c = globalThis.crypto;
  if (c?.getRandomValues) return c.getRandomValues(new Uint32Array(1))[0];
  return Math.floor(Math.random() * TWO_32) >>> 0;
}

function truncate(s: string, n = 24): string {
  return s.length > n ? `${s.slice(0, n)}…` : s;
}
