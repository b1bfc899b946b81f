/**
 * The JavaScript ONNX runtime (src/onnx-js.ts): every shipped model file, fp32 and fp16, against
 * onnxruntime-web WASM and the Python golden fixtures; the JS-first load and its hand-over to
 * WASM; operators on hand-made cases; clear errors for what it cannot run.
 */
import { readFileSync } from 'node:fs';
import { resolve } from 'node:path';
import { describe, expect, it } from 'vitest';
import { ActFormerModel, BACKEND_AGREEMENT_M, type BackendEvent } from '../../src/model';
import { erf, halfToFloat, JsSession, OnnxJsError, parseOnnx, SUPPORTED_OPS } from '../../src/onnx-js';
import { seededNoise } from '../../src/noise';
import { boneLengths } from '../../src/skeleton';
import { availableModelIds, diskFetch, goldenFixtures, loadOrtWeb, MODELS_DIR, readMeta } from './helpers';

const ids = availableModelIds();
const files = ids.flatMap((id) => {
  const m = readMeta(id);
  return [{ id, file: m.onnx.file }, ...(m.onnx_fp16 ? [{ id, file: m.onnx_fp16.file }] : [])];
});

const maxAbsDiff = (a: ArrayLike<number>, b: ArrayLike<number>) => {
  let m = 0;
  for (let i = 0; i < a.length; i++) m = Math.max(m, Math.abs(a[i] - b[i]));
  return m;
};

function feeds(meta: { latent_size: number; frames: number }, classIds: number[], seed: number) {
  const B = classIds.length;
  return {
    class_id: { type: 'int64', dims: [B], data: BigInt64Array.from(classIds, BigInt) },
    noise: { type: 'float32', dims: [B, meta.latent_size, meta.frames], data: seededNoise(seed, B, meta.latent_size, meta.frames) },
  };
}

describe.each(files)('$file on the JavaScript runtime', ({ id, file }) => {
  it('computes the joints onnxruntime WASM computes (≤ 1e-4 m), for a batch of mixed classes', async () => {
    const meta = readMeta(id);
    const bytes = new Uint8Array(readFileSync(resolve(MODELS_DIR, file)));
    const js = await JsSession.create(bytes);
    const ort = await loadOrtWeb();
    const session = await ort.InferenceSession.create(bytes, { executionProviders: ['wasm'] });
    try {
      expect(js.inputNames.sort()).toEqual(['class_id', 'noise']);
      expect(js.outputNames).toEqual(['joints']);
      const n = meta.classes.length;
      const classes = [0, (n - 1), Math.floor(n / 2)];
      const f = feeds(meta, classes, 1234);
      const got = (await js.run(f)).joints;
      const want = (await session.run({
        class_id: new ort.Tensor('int64', f.class_id.data, f.class_id.dims),
        noise: new ort.Tensor('float32', f.noise.data, f.noise.dims),
      })).joints;
      expect(got.dims).toEqual(want.dims.map(Number));
      expect(got.dims).toEqual([3, meta.persons, meta.frames, meta.joints.length, 3]);
      expect(maxAbsDiff(got.data, want.data as Float32Array)).toBeLessThanOrEqual(BACKEND_AGREEMENT_M);
    } finally {
      await session.release();
    }
  });
});

describe('golden fixtures (Python export vs the JavaScript runtime, <= 1e-4 m)', () => {
  const fixtures = goldenFixtures().filter((g) => ids.includes(g.id));
  it('exist', () => expect(fixtures.length).toBeGreaterThan(0));
  describe.each(fixtures)('$id', ({ id, path }) => {
    it('every case matches, with the limb lengths of the metadata', async () => {
      const golden = JSON.parse(readFileSync(path, 'utf8')) as { cases: { class_id: number; seed: number; joints: number[][][][] }[] };
      const { base, fetch } = diskFetch();
      const model = await ActFormerModel.load({ baseUrl: base, id, fetch, backend: 'js', getOrt: loadOrtWeb });
      try {
        expect(model.backend).toBe('js');
        for (const c of golden.cases) {
          const { motion } = await model.generate(c.class_id, c.seed, 1);
          expect(maxAbsDiff(motion.joints, c.joints.flat(3)), `class ${c.class_id} seed ${c.seed}`).toBeLessThanOrEqual(1e-4);
          const lengths = boneLengths(motion, model.skeleton.parents);
          const want = readMeta(id).limb_lengths;
          const J = motion.numJoints;
          let worst = 0;
          for (let f = 0; f < lengths.length / J; f++) {
            for (let j = 0; j < J; j++) if (model.skeleton.parents[j] >= 0) worst = Math.max(worst, Math.abs(lengths[f * J + j] - want[j]));
          }
          expect(worst).toBeLessThan(1e-3);
        }
      } finally {
        await model.dispose();
      }
    });
  });
});

describe('automatic mode with jsFirst: JavaScript first, then onnxruntime', () => {
  const id = ids[0];
  it('opens on JS without asking for onnxruntime, then moves to WASM with the same joints', async () => {
    const { base, fetch } = diskFetch();
    const asked: string[] = [];
    const events: BackendEvent[] = [];
    const model = await ActFormerModel.load({
      baseUrl: base, id, fetch, backend: 'auto', jsFirst: true, allowFp16: true,
      getOrt: (b) => { asked.push(b); return loadOrtWeb(); },
      onBackendChange: (e) => events.push(e),
    });
    try {
      expect(model.backend).toBe('js');
      expect(asked).toEqual([]);
      const onJs = (await model.generate(1, 77, 2)).motion.joints;
      const up = await model.leaveJavaScript(1, 77);
      expect(up?.chosen).toBe('wasm');
      expect(up!.maxDiffM!).toBeLessThanOrEqual(BACKEND_AGREEMENT_M);
      expect(up!.wasmMs!).toBeGreaterThan(0);
      expect(model.backend).toBe('wasm');
      expect(asked).toEqual(['wasm']);
      expect(events.map((e) => `${e.from}->${e.to}:${e.cause}`)).toEqual(['null->js:initial', 'js->wasm:upgraded']);
      const onWasm = (await model.generate(1, 77, 2));
      expect(onWasm.backend).toBe('wasm');
      expect(maxAbsDiff(onJs, onWasm.motion.joints)).toBeLessThanOrEqual(BACKEND_AGREEMENT_M);
      expect(await model.leaveJavaScript()).toBeNull();   // already moved
    } finally {
      await model.dispose();
    }
  });

  it('stays on JS, saying why, when onnxruntime cannot start', async () => {
    const { base, fetch } = diskFetch();
    const model = await ActFormerModel.load({
      baseUrl: base, id, fetch, backend: 'auto', jsFirst: true,
      getOrt: () => Promise.reject(new Error('WebAssembly is disabled')),
    });
    try {
      const up = await model.leaveJavaScript();
      expect(up?.chosen).toBe('js');
      expect(up?.reason).toMatch(/onnxruntime could not start \(WebAssembly is disabled\)/);
      expect(model.backend).toBe('js');
      expect((await model.generate(0, 5, 1)).backend).toBe('js');
    } finally {
      await model.dispose();
    }
  });

  it('without jsFirst, automatic mode opens WASM as before', async () => {
    const { base, fetch } = diskFetch();
    const model = await ActFormerModel.load({ baseUrl: base, id, fetch, backend: 'auto', getOrt: loadOrtWeb });
    try {
      expect(model.backend).toBe('wasm');
    } finally {
      await model.dispose();
    }
  });
});

// ---- hand-made graphs -------------------------------------------------------------------------

/** Minimal protobuf writer for test models. */
const enc = new TextEncoder();
function varint(n: number): number[] {
  const out: number[] = [];
  let v = BigInt.asUintN(64, BigInt(n));
  do {
    let b = Number(v & 0x7fn);
    v >>= 7n;
    if (v) b |= 0x80;
    out.push(b);
  } while (v);
  return out;
}
const field = (f: number, bytes: number[]) => [...varint(f * 8 + 2), ...varint(bytes.length), ...bytes];
const str = (f: number, s: string) => field(f, [...enc.encode(s)]);
const int = (f: number, n: number) => [...varint(f * 8), ...varint(n)];
function floatTensor(name: string, dims: number[], values: number[]) {
  const raw = new Uint8Array(new Float32Array(values).buffer);
  return [...dims.flatMap((d) => int(1, d)), ...int(2, 1), ...str(8, name), ...field(9, [...raw])];
}
function int64Tensor(name: string, dims: number[], values: (number | bigint)[]) {
  const raw = new Uint8Array(new BigInt64Array(values.map(BigInt)).buffer);
  return [...dims.flatMap((d) => int(1, d)), ...int(2, 7), ...str(8, name), ...field(9, [...raw])];
}
function valueInfo(name: string, elem: number, dims: number[]) {
  const shape = dims.flatMap((d) => field(1, int(1, d)));
  return [...str(1, name), ...field(2, field(1, [...int(1, elem), ...field(2, shape)]))];
}
type AttrSpec = { name: string; i?: number; ints?: number[]; f?: number };
function node(op: string, inputs: string[], outputs: string[], attrs: AttrSpec[] = []) {
  return [
    ...inputs.flatMap((i) => str(1, i)), ...outputs.flatMap((o) => str(2, o)), ...str(4, op),
    ...attrs.flatMap((a) => field(5, [
      ...str(1, a.name),
      ...(a.i !== undefined ? [...int(3, a.i), ...int(20, 2)] : []),
      ...(a.ints ? [...a.ints.flatMap((v) => int(8, v)), ...int(20, 7)] : []),
      ...(a.f !== undefined ? [...varint(2 * 8 + 5), ...new Uint8Array(new Float32Array([a.f]).buffer), ...int(20, 1)] : []),
    ])),
  ];
}
function model(nodes: number[][], inits: number[][], inputs: number[][], outputs: number[][], opset = 18): Uint8Array {
  const graph = [...nodes.flatMap((n) => field(1, n)), ...inits.flatMap((t) => field(5, t)), ...inputs.flatMap((v) => field(11, v)), ...outputs.flatMap((v) => field(12, v))];
  return new Uint8Array([...int(1, 10), ...field(8, [...str(1, ''), ...int(2, opset)]), ...field(7, graph)]);
}
const f32 = (dims: number[], values: number[]) => ({ type: 'float32', dims, data: new Float32Array(values) });

describe('operators on hand-made graphs', () => {
  it('broadcasting Add/Mul/Sub/Div in every layout, MatMul with batch broadcast', async () => {
    const bytes = model([
      node('Add', ['a', 'col'], ['s1']),          // [2,3] + [2,1]
      node('Mul', ['s1', 'row'], ['s2']),         // [2,3] * [3]
      node('Sub', ['k', 's2'], ['s3']),           // scalar - [2,3]
      node('Div', ['s3', 'two'], ['s4']),
      node('MatMul', ['s4', 'w'], ['y']),         // [2,3] x [2,3,2] -> [2,2,2]
    ], [
      floatTensor('col', [2, 1], [10, 20]), floatTensor('row', [3], [1, 2, 3]), floatTensor('k', [], [1]),
      floatTensor('two', [], [2]), floatTensor('w', [2, 3, 2], [1, 0, 0, 1, 1, 1, 2, 0, 0, 2, 1, -1]),
    ], [valueInfo('a', 1, [2, 3])], [valueInfo('y', 1, [2, 2, 2])]);
    const s = await JsSession.create(bytes);
    const y = (await s.run({ a: f32([2, 3], [1, 2, 3, 4, 5, 6]) })).y;
    // s4 = (1 - (a + col) * row) / 2
    const s4 = [0, 1].map((i) => [0, 1, 2].map((j) => (1 - ([1, 2, 3, 4, 5, 6][i * 3 + j] + [10, 20][i]) * [1, 2, 3][j]) / 2));
    const w = [[[1, 0], [0, 1], [1, 1]], [[2, 0], [0, 2], [1, -1]]];
    const want: number[] = [];
    for (let b = 0; b < 2; b++) for (let i = 0; i < 2; i++) for (let j = 0; j < 2; j++) want.push(s4[i].reduce((acc, v, k) => acc + v * w[b][k][j], 0));
    expect(y.dims).toEqual([2, 2, 2]);
    expect(Array.from(y.data)).toEqual(want);
  });

  it('Slice with negative start and step, Gather with a negative index, Transpose, Concat, Softmax', async () => {
    const bytes = model([
      node('Slice', ['x', 'st', 'en', 'ax', 'sp'], ['sl']),   // rows reversed: [-1 .. 0)
      node('Gather', ['x', 'idx'], ['g'], [{ name: 'axis', i: 1 }]),
      node('Transpose', ['sl'], ['t'], [{ name: 'perm', ints: [1, 0] }]),
      node('Concat', ['t', 'g'], ['c'], [{ name: 'axis', i: 1 }]),
      node('Softmax', ['c'], ['y'], [{ name: 'axis', i: -1 }]),
    ], [
      int64Tensor('st', [1], [-1]), int64Tensor('en', [1], [-(2n ** 63n) + 1n]), int64Tensor('ax', [1], [0]), int64Tensor('sp', [1], [-1]),
      int64Tensor('idx', [3], [-1, 0, 1]),
    ], [valueInfo('x', 1, [3, 3])], [valueInfo('y', 1, [3, 6])]);
    const s = await JsSession.create(bytes);
    const x = [0, 1, 2, 3, 4, 5, 6, 7, 8];
    const y = (await s.run({ x: f32([3, 3], x) })).y;
    // sl = rows 2,1,0; t = sl^T: t[i][j] = x[2-j][i]; g[i][k] = x[i][[2,0,1][k]]
    const rows = [0, 1, 2].map((i) => [...[0, 1, 2].map((j) => x[(2 - j) * 3 + i]), ...[2, 0, 1].map((k) => x[i * 3 + k])]);
    const soft = rows.map((r) => { const m = Math.max(...r); const e = r.map((v) => Math.exp(v - m)); const z = e.reduce((a, b) => a + b); return e.map((v) => v / z); });
    expect(y.dims).toEqual([3, 6]);
    soft.flat().forEach((v, i) => { expect(y.data[i]).toBeCloseTo(v, 6); });
  });

  it('LayerNormalization, ReduceL2 and ReduceMin (axes as input), Clip, Erf, Tanh', async () => {
    const bytes = model([
      node('LayerNormalization', ['x', 'g', 'b'], ['ln'], [{ name: 'axis', i: -1 }, { name: 'epsilon', f: 1e-5 }]),
      node('ReduceL2', ['x', 'last'], ['l2'], [{ name: 'keepdims', i: 0 }]),
      node('ReduceMin', ['x', 'last'], ['mn'], [{ name: 'keepdims', i: 1 }]),
      node('Clip', ['x', 'lo', 'hi'], ['cl']),
      node('Erf', ['x'], ['er']),
      node('Tanh', ['x'], ['th']),
    ], [
      floatTensor('g', [4], [1, 2, 1, 0.5]), floatTensor('b', [4], [0, 0, 1, 0]), int64Tensor('last', [1], [-1]),
      floatTensor('lo', [], [-0.5]), floatTensor('hi', [], [0.5]),
    ], [valueInfo('x', 1, [2, 4])], ['ln', 'l2', 'mn', 'cl', 'er', 'th'].map((n) => valueInfo(n, 1, [])));
    const s = await JsSession.create(bytes);
    const x = [-2, -0.25, 0.5, 3, 1, 1, 1, 1.5];
    const out = await s.run({ x: f32([2, 4], x) });
    for (let r = 0; r < 2; r++) {
      const row = x.slice(r * 4, r * 4 + 4);
      const mean = row.reduce((a, b) => a + b) / 4;
      const v = row.reduce((a, b) => a + (b - mean) ** 2, 0) / 4;
      row.forEach((xv, j) => { expect(out.ln.data[r * 4 + j]).toBeCloseTo(((xv - mean) / Math.sqrt(v + 1e-5)) * [1, 2, 1, 0.5][j] + [0, 0, 1, 0][j], 5); });
      expect(out.l2.data[r]).toBeCloseTo(Math.hypot(...row), 5);
      expect(out.mn.data[r]).toBe(Math.min(...row));
    }
    expect(out.l2.dims).toEqual([2]);
    expect(out.mn.dims).toEqual([2, 1]);
    expect(Array.from(out.cl.data)).toEqual(x.map((v) => Math.min(0.5, Math.max(-0.5, v))));
    x.forEach((v, i) => { expect(out.th.data[i]).toBeCloseTo(Math.tanh(v), 6); });
    x.forEach((v, i) => { expect(out.er.data[i]).toBeCloseTo(erf(v), 6); });
  });

  it('erf and half-float decoding are exact to float32', () => {
    // reference values (Abramowitz & Stegun table / mpmath)
    const table: [number, number][] = [[0, 0], [0.1, 0.1124629160182849], [0.5, 0.5204998778130465], [1, 0.8427007929497149],
      [2, 0.9953222650189527], [3.5, 0.9999992569016276], [-0.75, -0.7111556336535151], [5, 0.9999999999984626]];
    for (const [x, y] of table) expect(Math.abs(erf(x) - y)).toBeLessThan(1e-7);
    expect(halfToFloat(0x3c00)).toBe(1);
    expect(halfToFloat(0xc000)).toBe(-2);
    expect(halfToFloat(0x7bff)).toBe(65504);
    expect(halfToFloat(0x0001)).toBe(2 ** -24);
    expect(halfToFloat(0x7c00)).toBe(Number.POSITIVE_INFINITY);
    expect(halfToFloat(0x7e00)).toBeNaN();
  });
});

describe('errors name what is wrong', () => {
  it('an operator it does not implement, listed by name', async () => {
    const bytes = model([node('Conv', ['x', 'w'], ['y'])], [floatTensor('w', [1, 1, 1, 1], [1])], [valueInfo('x', 1, [1, 1, 2, 2])], [valueInfo('y', 1, [1, 1, 2, 2])]);
    await expect(JsSession.create(bytes)).rejects.toThrow(/does not implement "Conv"/);
    expect(SUPPORTED_OPS).toContain('MatMul');
  });

  it('truncated or foreign bytes, an old opset, wrong feeds', async () => {
    const bytes = new Uint8Array(readFileSync(resolve(MODELS_DIR, readMeta(ids[0]).onnx.file)));
    expect(() => parseOnnx(bytes.subarray(0, 5000))).toThrow(OnnxJsError);
    expect(() => parseOnnx(new TextEncoder().encode('<!doctype html><html>not a model</html>'))).toThrow(OnnxJsError);
    const old = model([node('Identity', ['x'], ['y'])], [], [valueInfo('x', 1, [1])], [valueInfo('y', 1, [1])], 11);
    expect(() => parseOnnx(old)).toThrow(/opset 11/);
    const s = await JsSession.create(model([node('Identity', ['x'], ['y'])], [], [valueInfo('x', 1, [2])], [valueInfo('y', 1, [2])]));
    await expect(s.run({})).rejects.toThrow(/input "x" was not given/);
    await expect(s.run({ x: f32([3], [1, 2, 3]) })).rejects.toThrow(/input "x" has shape \[3\], the model expects \[2\]/);
    await expect(s.run({ x: { type: 'int64', dims: [2], data: BigInt64Array.of(1n, 2n) } })).rejects.toThrow(/must be float32/);
  });

  it('a JavaScript-runtime session that fails on its first run (as the worker reports it) moves the model to WASM', async () => {
    const { base, fetch } = diskFetch();
    const events: BackendEvent[] = [];
    const model0 = await ActFormerModel.load({
      baseUrl: base, id: ids[0], fetch, backend: 'auto', jsFirst: true, getOrt: loadOrtWeb, onBackendChange: (e) => events.push(e),
      createJsSession: async () => ({
        inputNames: [], outputNames: ['joints'], release: async () => undefined,
        run: () => Promise.reject(new OnnxJsError('the JavaScript runtime does not implement "Conv"')),
      }),
    });
    try {
      expect(model0.backend).toBe('js');
      const r = await model0.generate(0, 3, 1);
      expect(r.backend).toBe('wasm');
      expect(events.map((e) => `${e.from}->${e.to}:${e.cause}`)).toEqual(['null->js:initial', 'js->wasm:fallback']);
      expect(events[1].reason).toMatch(/JavaScript runtime cannot run this model: .*Conv/);
    } finally {
      await model0.dispose();
    }
  });

  it('a model the page cannot run on JS falls back to WASM with the reason', async () => {
    // the load path: an unsupported model on backend 'js' opens WASM and says why
    const { base, fetch } = diskFetch();
    const model0 = await ActFormerModel.load({
      baseUrl: base, id: ids[0], fetch, backend: 'js', getOrt: loadOrtWeb,
      createJsSession: () => Promise.reject(new OnnxJsError('the JavaScript runtime does not implement "Conv"')),
    });
    try {
      expect(model0.backend).toBe('wasm');
      expect(model0.backendReason).toMatch(/JavaScript runtime cannot run this model .*Conv.*using WASM/);
    } finally {
      await model0.dispose();
    }
  });
});
