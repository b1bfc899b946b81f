import { createHash } from 'node:crypto';
import { existsSync, readFileSync } from 'node:fs';
import { resolve } from 'node:path';
import { describe, expect, it } from 'vitest';
import { mulberry32, normals, parseSeed, seededNoise, uint32Stream, UINT32_MAX } from '../../src/noise';
import { FIXTURES_DIR } from './helpers';

// Computed with Python export/actformer/noise.py (the reference implementation).
const PY_VECTORS = [
  { seed: 0, uint32: [1144304738, 1416247, 958946056, 627933444, 2007157716, 2340967985],
    normals: [1.6264322996139526, 0.0033697353210300207, 1.0509958267211914, 1.3762763738632202, -1.184387445449829, -0.34449246525764465, -0.5844050049781799] },
  { seed: 1, uint32: [2693262067, 11749833, 2265367787, 4213581821, 4159151403, 1207330352],
    normals: [0.9659740328788757, 0.016605805605649948, 1.123104214668274, -0.13435253500938416, -0.04922786355018616, 0.24868126213550568, -0.1808914989233017] },
  { seed: 42, uint32: [2581720956, 1925393290, 3661312704, 2876485805, 750819978, 2261697747],
    normals: [-0.9561622142791748, 0.32207024097442627, -0.27302610874176025, -0.4946727454662323, -1.8416272401809692, -0.3106057345867157, -1.1408820152282715] },
  { seed: 2147483648, uint32: [3524353788, 1924613307, 3365584844, 2199219949, 3602660773, 1806097541],
    normals: [-0.595751941204071, 0.2014281451702118, -0.696344792842865, -0.05280439928174019, -0.5204924941062927, 0.2839544117450714, 0.4306490123271942] },
  { seed: 4294967295, uint32: [3850105811, 813802916, 3073704848, 4054706436, 3630262831, 2315588663],
    normals: [0.17357398569583893, 0.4342334568500519, 0.7679884433746338, -0.2816281318664551, -0.5624472498893738, -0.14117678999900818, -0.867102861404419] },
];
// sha256 of seeded_noise(seed, batch, 120, 60).astype('<f4').tobytes() in Python: bit-identity.
const PY_SHA = [
  { seed: 7, batch: 2, sha: 'f6b33ed9a954afcaa6287ca9ebb6e130786eff149b9efdfaf3b279c8fc569bd5' },
  { seed: 4294967295, batch: 2, sha: '4a0012ecf6ef67e1e90536543ee94d798b44e8a519cade6448dba2f9dd38dcf8' },
  { seed: 123456789, batch: 1, sha: '92cb9f64a19328fda25fc2c27c467c766af2f782ce7e932ce43641d9ff82298b' },
];

function sha256(a: Float32Array): string {
  return createHash('sha256').update(new Uint8Array(a.buffer, a.byteOffset, a.byteLength)).digest('hex');
}

describe('mulberry32 + Box–Muller (bit-identical with Python)', () => {
  it.each(PY_VECTORS)('seed $seed: uint32 stream and normals', ({ seed, uint32, normals: n }) => {
    expect(uint32Stream(seed, uint32.length)).toEqual(uint32);
    const got = normals(seed, n.length); // odd count: last sine deviate discarded
    // Exact: the reference values are float32s printed as float64.
    expect(Array.from(got)).toEqual(n.map((x) => Math.fround(x)));
  });

  it.each(PY_SHA)('seededNoise($seed, $batch, 120, 60) has the same bytes as Python', ({ seed, batch, sha }) => {
    expect(sha256(seededNoise(seed, batch, 120, 60))).toBe(sha);
  });

  it('sample b of a batch uses seed (s + b) mod 2^32, channel-major', () => {
    const batch = seededNoise(UINT32_MAX - 1, 3, 2, 3);
    expect(Array.from(batch.subarray(6, 12))).toEqual(Array.from(normals(UINT32_MAX, 6)));
    expect(Array.from(batch.subarray(12, 18))).toEqual(Array.from(normals(0, 6)));
  });

  it('rejects seeds that are not uint32', () => {
    expect(() => mulberry32(-1)).toThrow(RangeError);
    expect(() => mulberry32(2 ** 32)).toThrow(RangeError);
    expect(() => mulberry32(1.5)).toThrow(RangeError);
  });
});

describe('tests/fixtures/noise-golden.json (written by the Python export)', () => {
  const path = resolve(FIXTURES_DIR, 'noise-golden.json');
  const present = existsSync(path);
  it.skipIf(!present)('matches every golden vector', () => {
    const cases = goldenCases(JSON.parse(readFileSync(path, 'utf8')));
    expect(cases.length).toBeGreaterThan(0);
    for (const c of cases) {
      if (c.uint32) expect(uint32Stream(c.seed, c.uint32.length), `seed ${c.seed} uint32`).toEqual(c.uint32);
      if (c.normals) {
        const got = normals(c.seed, c.normals.length);
        c.normals.forEach((v, i) => { expect(Math.abs(got[i] - v), `seed ${c.seed} normal ${i}`).toBeLessThanOrEqual(1e-7); });
      }
    }
  });
  it.skipIf(!present)('matches the batch case (seed wrap-around, channel-major layout)', () => {
    const doc = JSON.parse(readFileSync(path, 'utf8')) as { batch_case?: { seed: number; batch: number; latent_size: number; frames: number; noise: number[][][] } };
    const bc = doc.batch_case;
    if (!bc) return;
    const got = seededNoise(bc.seed, bc.batch, bc.latent_size, bc.frames);
    const want = bc.noise.flat(2);
    expect(got.length).toBe(want.length);
    want.forEach((v, i) => { expect(Math.abs(got[i] - v), `value ${i}`).toBeLessThanOrEqual(1e-7); });
  });
  it.runIf(!present)('is not there yet (skipped until `python -m actformer.export` writes it)', () => {
    console.warn(`noise golden fixture missing: ${path}`);
  });
});

interface GoldenCase { seed: number; uint32?: number[]; normals?: number[] }

/** Accepts the fixture as {cases|vectors: [...]} or a bare list; per case a seed, uint32s and normals. */
function goldenCases(doc: unknown): GoldenCase[] {
  const d = doc as Record<string, unknown>;
  const list = (Array.isArray(doc) ? doc : (d.cases ?? d.vectors ?? d.seeds_cases)) as Record<string, unknown>[];
  if (!Array.isArray(list)) throw new Error('noise-golden.json: no list of cases found');
  const pick = (c: Record<string, unknown>, keys: string[]) => keys.map((k) => c[k]).find((v) => Array.isArray(v)) as number[] | undefined;
  return list.map((c) => ({
    seed: Number(c.seed),
    uint32: pick(c, ['uint32', 'uint32s', 'uint32_outputs', 'outputs', 'raw', 'ints']),
    normals: pick(c, ['normals', 'normal', 'deviates', 'normal_deviates', 'gaussians']),
  }));
}

describe('parseSeed', () => {
  it('accepts uint32 integers', () => {
    expect(parseSeed('0')).toEqual({ ok: true, seed: 0, reduced: false });
    expect(parseSeed(' 4294967295 ')).toEqual({ ok: true, seed: UINT32_MAX, reduced: false });
  });
  it('reduces out-of-range integers modulo 2^32, with a message', () => {
    const r = parseSeed('4294967296');
    expect(r.ok && r.seed).toBe(0);
    expect(r.ok && r.reduced).toBe(true);
    expect(parseSeed('-1')).toMatchObject({ ok: true, seed: UINT32_MAX, reduced: true });
    expect(parseSeed('123456789012345678901234567890')).toMatchObject({ ok: true, reduced: true });
  });
  it('rejects non-integers with a message', () => {
    for (const bad of ['', 'abc', '1.5', '1e3', '0x10', 'NaN']) {
      const r = parseSeed(bad);
      expect(r.ok).toBe(false);
      expect(!r.ok && r.message).toMatch(/whole number/);
    }
  });
});
