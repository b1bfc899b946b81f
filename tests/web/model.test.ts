/**
 * Every model listed in public/models/manifest.json, run on onnxruntime-web (WASM, Node):
 * loading + sha256, output shape, finiteness, limb lengths, determinism, golden parity.
 */
import { readFileSync } from 'node:fs';
import { resolve } from 'node:path';
import { afterAll, beforeAll, describe, expect, it, vi } from 'vitest';
import { ActFormerModel, ModelLoadError, validateMeta, webGpuAdapter, type ModelMeta, type Progress } from '../../src/model';
import { META_SCHEMA, metaErrors } from '../../src/schema';
import { boneLengths, allFinite, type Motion } from '../../src/skeleton';
import { availableModelIds, diskFetch, FIXTURES_DIR, goldenFixtures, loadOrtWeb, manifestIds, MODELS_DIR, readMeta } from './helpers';

const ids = availableModelIds();

describe('manifest', () => {
  it('lists at least one model present on disk', () => {
    expect(ids.length, `no loadable model in ${MODELS_DIR}/manifest.json`).toBeGreaterThan(0);
  });
  it('every listed model has metadata and an ONNX file', () => {
    expect(availableModelIds()).toEqual(manifestIds());
  });
});

function maxAbsDiff(a: ArrayLike<number>, b: ArrayLike<number>): number {
  let m = 0;
  for (let i = 0; i < a.length; i++) m = Math.max(m, Math.abs(a[i] - b[i]));
  return m;
}

describe.each(ids)('model %s', (id) => {
  let model: ActFormerModel;
  let meta: ModelMeta;
  const progress: Progress[] = [];
  let single: Motion;

  beforeAll(async () => {
    meta = readMeta(id);
    const { base, fetch } = diskFetch();
    model = await ActFormerModel.load({
      baseUrl: base, id, fetch, backend: 'auto', getOrt: loadOrtWeb, onProgress: (p) => progress.push(p),
    });
    single = (await model.generate(0, 1234, 1)).motion;
  });
  afterAll(async () => { await model?.dispose(); });

  it('loads (size + sha256 verified, WASM in Node) with progress reports', () => {
    expect(model.backend).toBe('wasm');
    expect(model.sizeBytes).toBe(meta.onnx.bytes);
    expect(progress.some((p) => p.phase === 'download')).toBe(true);
    expect(progress.at(-1)?.fraction).toBe(1);
    expect(meta.persons).toBeGreaterThanOrEqual(1);
    expect(meta.persons).toBeLessThanOrEqual(5);
  });

  it('outputs joints [B, P, T, 25, 3], all finite, for B = 1 and B = 3', async () => {
    expect(single.joints.length).toBe(meta.persons * meta.frames * 25 * 3);
    expect(allFinite(single.joints)).toBe(true);
    const r = await model.generate(meta.classes.length - 1, 7, 3);
    expect(r.motion.batch).toBe(3);
    expect(r.motion.joints.length).toBe(3 * meta.persons * meta.frames * 25 * 3);
    expect(allFinite(r.motion.joints)).toBe(true);
    expect(r.ms).toBeGreaterThan(0);
  });

  it('bone lengths equal the metadata limb_lengths (within 1e-3 m)', () => {
    const lengths = boneLengths(single, model.skeleton.parents);
    const J = single.numJoints;
    let worst = 0;
    for (let f = 0; f < lengths.length / J; f++) {
      for (let j = 0; j < J; j++) {
        if (model.skeleton.parents[j] < 0) continue;
        worst = Math.max(worst, Math.abs(lengths[f * J + j] - meta.limb_lengths[j]));
      }
    }
    expect(worst).toBeLessThanOrEqual(1e-3);
  });

  it('same seed and class give identical joints; another seed or class differs', async () => {
    const again = (await model.generate(0, 1234, 1)).motion;
    expect(maxAbsDiff(again.joints, single.joints)).toBe(0);
    const otherSeed = (await model.generate(0, 1235, 1)).motion;
    expect(maxAbsDiff(otherSeed.joints, single.joints)).toBeGreaterThan(1e-3);
    if (meta.classes.length > 1) {
      const otherClass = (await model.generate(1, 1234, 1)).motion;
      expect(maxAbsDiff(otherClass.joints, single.joints)).toBeGreaterThan(1e-3);
    }
  });

  it('a batch started at seed s equals single runs at s, s+1, ... (mod 2^32)', async () => {
    const batch = (await model.generate(0, 4294967295, 2)).motion;
    expect(batch.seeds).toEqual([4294967295, 0]);
    const n = meta.persons * meta.frames * 25 * 3;
    const a = (await model.generate(0, 4294967295, 1)).motion.joints;
    const b = (await model.generate(0, 0, 1)).motion.joints;
    expect(maxAbsDiff(batch.joints.subarray(0, n), a)).toBeLessThanOrEqual(1e-5);
    expect(maxAbsDiff(batch.joints.subarray(n), b)).toBeLessThanOrEqual(1e-5);
  });

  it('rejects bad class ids and seeds', async () => {
    await expect(model.generate(meta.classes.length, 1, 1)).rejects.toThrow(RangeError);
    await expect(model.generate(0, -1, 1)).rejects.toThrow(RangeError);
    await expect(model.generate(0, 2 ** 32, 1)).rejects.toThrow(RangeError);
  });
});

describe('golden fixtures (Python export vs onnxruntime-web WASM, <= 1e-4 m)', () => {
  const fixtures = goldenFixtures().filter((g) => ids.includes(g.id));
  it('exist for at least one model', () => {
    expect(fixtures.length).toBeGreaterThan(0);
  });
  describe.each(fixtures)('$id', ({ id, path }) => {
    it('every case matches', async () => {
      const golden = JSON.parse(readFileSync(path, 'utf8')) as { id: string; cases: { class_id: number; seed: number; joints: number[][][][] }[] };
      expect(golden.id).toBe(id);
      expect(golden.cases.length).toBeGreaterThan(0);
      const { base, fetch } = diskFetch();
      const model = await ActFormerModel.load({ baseUrl: base, id, fetch, backend: 'wasm', getOrt: loadOrtWeb });
      try {
        for (const c of golden.cases) {
          const got = (await model.generate(c.class_id, c.seed, 1)).motion.joints;
          const want = c.joints.flat(3);
          expect(want.length).toBe(got.length);
          expect(maxAbsDiff(got, want), `class ${c.class_id} seed ${c.seed}`).toBeLessThanOrEqual(1e-4);
        }
      } finally {
        await model.dispose();
      }
    });
  });
});

describe('fp16 model files (onnx_fp16), where the metadata lists one', () => {
  const withHalf = ids.filter((id) => readMeta(id).onnx_fp16);
  it.runIf(withHalf.length === 0)('none listed', () => undefined);
  describe.each(withHalf)('%s', (id) => {
    it('loads (sha256 verified), runs on WASM, stays within 1 mm (+ margin) of fp32', async () => {
      const meta = readMeta(id);
      const { base, fetch } = diskFetch();
      const notices: string[] = [];
      const half = await ActFormerModel.load({ baseUrl: base, id, fetch, backend: 'wasm', allowFp16: true, getOrt: loadOrtWeb, onNotice: (t) => notices.push(t) });
      const full = await ActFormerModel.load({ baseUrl: base, id, fetch, backend: 'wasm', getOrt: loadOrtWeb });
      try {
        expect(notices).toEqual([]);
        expect(half.fp16).toBe(true);
        expect(half.sizeBytes).toBe(meta.onnx_fp16!.bytes);
        expect(half.sizeBytes).toBeLessThan(full.sizeBytes);
        const a = (await half.generate(0, 42, 2)).motion.joints;
        const b = (await full.generate(0, 42, 2)).motion.joints;
        expect(allFinite(a)).toBe(true);
        expect(maxAbsDiff(a, b)).toBeLessThanOrEqual(Math.max(1.5e-3, 2 * (meta.onnx_fp16!.max_abs_diff_m ?? 0)));
      } finally {
        await half.dispose();
        await full.dispose();
      }
    });
  });
  it.runIf(withHalf.length > 0)('a broken fp16 file falls back to fp32 with a notice', async () => {
    const id = withHalf[0];
    const meta = readMeta(id);
    const good = diskFetch();
    const fetch = (async (input: RequestInfo | URL, init?: RequestInit) =>
      String(input).endsWith(meta.onnx_fp16!.file) ? new Response('gone', { status: 404 }) : good.fetch(input, init)) as typeof globalThis.fetch;
    const notices: string[] = [];
    const m = await ActFormerModel.load({ baseUrl: good.base, id, fetch, backend: 'wasm', allowFp16: true, getOrt: loadOrtWeb, onNotice: (t) => notices.push(t) });
    expect(m.fp16).toBe(false);
    expect(notices.join()).toMatch(/fp16.*fp32/);
    await m.dispose();
  });
});

describe('load errors', () => {
  const id = ids[0];
  const good = diskFetch();
  const meta = id ? readMeta(id) : undefined;

  async function loadWith(patch: (res: Response, url: string) => Promise<Response> | Response) {
    const fetch = (async (input: RequestInfo | URL, init?: RequestInit) => {
      const res = await good.fetch(input, init);
      return patch(res, String(input));
    }) as typeof globalThis.fetch;
    return ActFormerModel.load({ baseUrl: good.base, id, fetch, backend: 'wasm', getOrt: loadOrtWeb });
  }

  it.runIf(!!id)('a missing ONNX file → kind "missing"', async () => {
    const err = await loadWith((res, url) => (url.endsWith('.onnx') ? new Response('nope', { status: 404 }) : res)).catch((e) => e);
    expect(err).toBeInstanceOf(ModelLoadError);
    expect(err.kind).toBe('missing');
    expect(err.message).toMatch(/missing/);
  });

  it.runIf(!!id)('a truncated ONNX file → kind "truncated"', async () => {
    const err = await loadWith(async (res, url) => {
      if (!url.endsWith('.onnx')) return res;
      const b = new Uint8Array(await res.arrayBuffer());
      return new Response(b.subarray(0, b.length >> 1));
    }).catch((e) => e);
    expect(err).toBeInstanceOf(ModelLoadError);
    expect(err.kind).toBe('truncated');
  });

  it.runIf(!!id)('a corrupted ONNX file (same size) → kind "checksum"', async () => {
    const err = await loadWith(async (res, url) => {
      if (!url.endsWith('.onnx')) return res;
      const b = new Uint8Array(await res.arrayBuffer());
      b[b.length >> 1] ^= 0xff;
      return new Response(b);
    }).catch((e) => e);
    expect(err).toBeInstanceOf(ModelLoadError);
    expect(err.kind).toBe('checksum');
    expect(err.message).toMatch(/sha256/);
  });

  it.runIf(!!id)('missing metadata → kind "missing"; broken metadata → kind "metadata"', async () => {
    const { base, fetch } = diskFetch();
    const e1 = await ActFormerModel.load({ baseUrl: base, id: 'no-such-model', fetch, getOrt: loadOrtWeb }).catch((e) => e);
    expect(e1.kind).toBe('missing');
    const e2 = await ActFormerModel.load({
      baseUrl: base, id, fetch, getOrt: loadOrtWeb, meta: { ...meta!, limb_lengths: [1] },
    }).catch((e) => e);
    expect(e2.kind).toBe('metadata');
  });
});

describe('metadata contract (export/actformer/model_meta.schema.json)', () => {
  interface Case { set?: (string | number)[]; delete?: (string | number)[]; value?: unknown; error: string }
  const spec = JSON.parse(readFileSync(resolve(FIXTURES_DIR, 'meta-contract-cases.json'), 'utf8')) as { base: string; cases: Case[] };
  const edited = (meta: ModelMeta, c: Case) => {
    const out = structuredClone(meta) as unknown as Record<string | number, unknown>;
    const path = (c.set ?? c.delete)!;
    let node = out;
    for (const k of path.slice(0, -1)) {
      node[k] ??= {};
      node = node[k] as Record<string | number, unknown>;
    }
    const last = path[path.length - 1];
    if (c.set) node[last] = c.value;
    else delete node[last];
    return out as unknown as ModelMeta;
  };

  it('shipped metadata conforms', () => {
    for (const id of manifestIds()) expect(metaErrors(readMeta(id)), id).toEqual([]);
  });

  it.each(spec.cases)('rejects $error (the same cases as the Python validator)', (c) => {
    const meta = edited(readMeta(spec.base), c);
    expect(metaErrors(meta).join('\n')).toContain(c.error);
    expect(() => validateMeta(meta, 'edited.json')).toThrow(ModelLoadError);
  });
});

describe('the ModelMeta type follows the schema', () => {
  // A drift check between the hand-written interface and the schema it describes: the same
  // top-level keys, and optional exactly where the schema does not require them.
  const source = readFileSync(resolve(import.meta.dirname, '../../src/model.ts'), 'utf8');
  const body = source.slice(source.indexOf('export interface ModelMeta {'));
  const fields = [...body.slice(0, body.indexOf('\n}\n')).matchAll(/^ {2}(\w+)(\??):/gm)].map((m) => ({ key: m[1], optional: m[2] === '?' }));
  const schema = META_SCHEMA;

  it('has the schema\'s keys, optional where the schema says so', () => {
    expect(fields.map((f) => f.key).sort()).toEqual(Object.keys(schema.properties!).sort());
    expect(fields.filter((f) => !f.optional).map((f) => f.key).sort()).toEqual([...schema.required!].sort());
  });
});

describe('WebGPU adapter kinds (backend by measurement)', () => {
  const withGpu = async (adapter: unknown) => {
    vi.stubGlobal('navigator', { gpu: { requestAdapter: async () => adapter } });
    try {
      return await webGpuAdapter();
    } finally {
      vi.unstubAllGlobals();
    }
  };

  it('tells software adapters from hardware ones', async () => {
    expect((await withGpu({ info: { vendor: 'google', architecture: 'swiftshader', description: 'SwiftShader Device' } })).kind).toBe('software');
    expect((await withGpu({ isFallbackAdapter: true, info: { vendor: 'x' } })).kind).toBe('software');
    expect((await withGpu({ info: { vendor: 'mesa', description: 'llvmpipe (LLVM 17.0.6, 256 bits)' } })).kind).toBe('software');
    expect((await withGpu({ info: { vendor: 'nvidia', architecture: 'ada' } })).kind).toBe('hardware');
    expect((await withGpu(null)).kind).toBe('none');
  });

  it.runIf(!!ids[0])('without an adapter the measurement keeps WASM and says why', async () => {
    const { base, fetch } = diskFetch();
    const model = await ActFormerModel.load({ baseUrl: base, id: ids[0], fetch, getOrt: loadOrtWeb });
    try {
      expect(model.backend).toBe('wasm');
      const trial = await model.measureBackends(0, 1, 1);
      expect(trial).toMatchObject({ kind: 'none', chosen: 'wasm' });
      expect(model.backend).toBe('wasm');
      expect((await model.generate(0, 1, 1)).motion.batch).toBe(1);   // still usable
    } finally {
      await model.dispose();
    }
  });
});
