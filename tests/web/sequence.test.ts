/**
 * Sequences (src/sequence.ts, docs/contract.md "Sequences"): the text form, the joins on a fake
 * model whose clips are moved and turned copies of one pose, and on the shipped bandai-1p model
 * (WASM): lengths, bone lengths, seams, candidates, loop, in place, foot cleanup, and the golden
 * fixtures Python wrote from the same ONNX files.
 */
import { readFileSync } from 'node:fs';
import { afterAll, beforeAll, describe, expect, it } from 'vitest';
import { ActFormerModel, type ClassMeta } from '../../src/model';
import {
  composeSequence, DEFAULT_SEQUENCE_OPTIONS, formatSequence, parseSequence, SequenceError, sequenceLength, sequenceModel,
  type SequenceModel, type SequenceOptions, type SequenceResult,
} from '../../src/sequence';
import { boneLengths, jointOffset, NTU_PARENTS, type Motion } from '../../src/skeleton';
import { availableModelIds, diskFetch, loadOrtWeb, readMeta, sequenceFixtures } from './helpers';

const CLASSES: ClassMeta[] = [
  { index: 0, name: 'walk', label: 'Walk' }, { index: 1, name: 'bow', label: 'Bow' }, { index: 2, name: 'bye', label: 'Wave bye' },
];
const opts = (o: Partial<SequenceOptions> = {}): SequenceOptions => ({ ...DEFAULT_SEQUENCE_OPTIONS, ...o });

describe('sequence text form', () => {
  it('reads actions by name, label or index, optional seed and frames', () => {
    expect(parseSequence('walk:7,bye,bow:*:40', CLASSES, 60)).toEqual([
      { action: 0, seed: 7, frames: null }, { action: 2, seed: null, frames: null }, { action: 1, seed: null, frames: 40 },
    ]);
    expect(parseSequence(' Wave bye :3 , 1::16 ', CLASSES, 60)).toEqual([
      { action: 2, seed: 3, frames: null }, { action: 1, seed: null, frames: 16 },
    ]);
  });
  it('round-trips through formatSequence', () => {
    const steps = parseSequence('walk:7,bye,bow:*:40,walk:4294967295:60', CLASSES, 60);
    expect(formatSequence(steps, CLASSES)).toBe('walk:7,bye,bow:*:40,walk:4294967295:60');
    expect(parseSequence(formatSequence(steps, CLASSES), CLASSES, 60)).toEqual(steps);
  });
  it.each([
    ['', /empty/],
    ['walk,,bow', /Step 2 .*action is missing/],
    ['walk,jump', /Step 2 \(“jump”\): unknown action “jump”; choose one of: walk, bow, bye/],
    ['walk:-1', /Step 1 .*seed must be an integer/],
    ['walk:4294967296', /seed must be/],
    ['walk:1:10', /Step 1 .*frames must be 16 to 60/],
    ['walk:1:61', /frames must be 16 to 60/],
    ['walk:1:x', /frames must be a whole number/],
    ['walk:1:20:3', /action\[:seed\[:frames\]\]/],
  ])('rejects %j with a message naming the step', (text, re) => {
    expect(() => parseSequence(text, CLASSES, 60)).toThrow(SequenceError);
    expect(() => parseSequence(text, CLASSES, 60)).toThrow(re);
  });
  it('knows the output length before any run', () => {
    const steps = parseSequence('walk,bye:1:40,bow', CLASSES, 60);
    expect(sequenceLength(steps, 60, { blend: 8, loop: false, tail: 4 })).toBe(56 + 40 + 56 - 2 * 8);
    expect(sequenceLength(steps, 60, { blend: 8, loop: true, tail: 0 })).toBe(60 + 40 + 60 - 3 * 8);
  });
});

// A fake model: a standing figure facing a seed-dependent direction at a seed-dependent place,
// walking forward at 1 m/s — every clip of it is a rigid copy of one motion.
const T = 60, J = 25;
function fakeModel(): SequenceModel & { calls: [number, number, number][] } {
  const lengths = new Array(J).fill(0.2);
  lengths[0] = 0;
  const calls: [number, number, number][] = [];
  return {
    persons: 1, frames: T, fps: 30, numJoints: J, parents: NTU_PARENTS, limbLengths: lengths, calls,
    run: async (classId, seed, batch) => {
      calls.push([classId, seed, batch]);
      const out = new Float32Array(batch * T * J * 3);
      for (let b = 0; b < batch; b++) {
        const s = (seed + b) >>> 0;
        const yaw = (s % 7) * 0.7, ox = (s % 5) * 1.3, oz = (s % 3) * -0.9;
        const c = Math.cos(yaw), sn = Math.sin(yaw);
        for (let t = 0; t < T; t++) {
          const m: Motion = { joints: out, batch, persons: 1, frames: T, numJoints: J, fps: 30, classId, seeds: [] };
          // body frame: left = +x, forward = +z; walking forward
          const local: [number, number, number][] = tpose(t / 30);
          for (let j = 0; j < J; j++) {
            const [x, y, z] = local[j];
            const o = jointOffset(m, b, 0, t, j);
            out[o] = ox + x * c + z * sn; out[o + 1] = y; out[o + 2] = oz - x * sn + z * c;
          }
        }
      }
      return out;
    },
  };
}
function tpose(time: number): [number, number, number][] {
  const pts: [number, number, number][] = new Array(J);
  const dirs: Record<number, [number, number, number]> = {};
  for (let j = 1; j < J; j++) dirs[j] = [0, 1, 0];
  for (const j of [4, 5, 6, 7, 21, 22]) dirs[j] = [1, 0, 0];
  for (const j of [8, 9, 10, 11, 23, 24]) dirs[j] = [-1, 0, 0];
  dirs[12] = [1, -0.3, 0]; dirs[16] = [-1, -0.3, 0];
  for (const j of [13, 14, 17, 18]) dirs[j] = [0, -1, 0];
  dirs[15] = [0, 0, 1]; dirs[19] = [0, 0, 1];
  const order = [0, 1, 20, 2, 3, 4, 5, 6, 7, 21, 22, 8, 9, 10, 11, 23, 24, 12, 13, 14, 15, 16, 17, 18, 19];
  for (const j of order) {
    if (j === 0) { pts[0] = [0, 0.9, time * 1.0]; continue; }
    const p = pts[NTU_PARENTS[j]], d = dirs[j], n = Math.hypot(...d);
    pts[j] = [p[0] + 0.2 * d[0] / n, p[1] + 0.2 * d[1] / n, p[2] + 0.2 * d[2] / n];
  }
  return pts;
}

function rootAt(m: Motion, t: number, p = 0): [number, number, number] {
  const o = jointOffset(m, 0, p, t, 0);
  return [m.joints[o], m.joints[o + 1], m.joints[o + 2]];
}
/** Largest per-frame joint displacement between frames t-1 and t, over persons and joints. */
function jointStep(m: Motion, t: number): number {
  let worst = 0;
  for (let p = 0; p < m.persons; p++) {
    for (let j = 0; j < m.numJoints; j++) {
      const a = jointOffset(m, 0, p, t - 1, j), b = jointOffset(m, 0, p, t, j);
      worst = Math.max(worst, Math.hypot(m.joints[b] - m.joints[a], m.joints[b + 1] - m.joints[a + 1], m.joints[b + 2] - m.joints[a + 2]));
    }
  }
  return worst;
}
function maxBoneError(m: Motion, lengths: ArrayLike<number>): number {
  const bl = boneLengths(m, NTU_PARENTS);
  let e = 0;
  for (let i = 0; i < bl.length; i++) if (i % J) e = Math.max(e, Math.abs(bl[i] - lengths[i % J]));
  return e;
}

describe('sequence joins (fake model: rigid copies of one walk)', () => {
  it('each clip continues where the previous ended: no jump in position or facing', async () => {
    const model = fakeModel();
    const r = await composeSequence(model, parseSequence('walk:1,walk:2,walk:3', CLASSES, 60), opts());
    expect(r.motion.frames).toBe(3 * 56 - 2 * 8);
    // a steady 1 m/s walk throughout: every frame step is 1/30 m, the joins included
    for (let t = 1; t < r.motion.frames; t++) {
      const a = rootAt(r.motion, t - 1), b = rootAt(r.motion, t);
      expect(Math.hypot(b[0] - a[0], b[2] - a[2])).toBeCloseTo(1 / 30, 4);
      expect(jointStep(r.motion, t)).toBeLessThan(1 / 30 + 1e-4);
    }
    expect(maxBoneError(r.motion, model.limbLengths)).toBeLessThan(1e-5);
  });
  it('runs one batch of K candidates per unpinned later step, at seeds S + 16 i', async () => {
    const model = fakeModel();
    const r = await composeSequence(model, parseSequence('walk,bow:9,bye,walk', CLASSES, 60), opts({ seed: 100, candidates: 5 }));
    expect(model.calls).toEqual([[0, 100, 1], [1, 9, 1], [2, 132, 5], [0, 148, 5]]);
    expect(r.steps.map((s) => s.seed)[1]).toBe(9);
    expect(r.steps[2].seed).toBeGreaterThanOrEqual(132);
    expect(r.steps[2].seed).toBeLessThan(137);
    expect(r.steps[2].cost).toBeLessThanOrEqual(r.steps[2].cost0);
  });
  it('loops back to its start: the wrap is as smooth as the rest, root and facing included', async () => {
    const model = fakeModel();
    const r = await composeSequence(model, parseSequence('walk:1,walk:2', CLASSES, 60), opts({ loop: true }));
    const m = r.motion;
    expect(m.frames).toBe(2 * 56 - 2 * 8);
    const last = rootAt(m, m.frames - 1), first = rootAt(m, 0);
    // the walk's 3.7 m of travel is spread over the loop, so the wrap is one ordinary step
    const wrap = Math.hypot(first[0] - last[0], first[2] - last[2]);
    const inner = Math.hypot(rootAt(m, 1)[0] - first[0], rootAt(m, 1)[2] - first[2]);
    expect(Math.abs(wrap - inner)).toBeLessThan(0.01);
  });
  it('in place: the persons\' mean root stays where it started', async () => {
    const r = await composeSequence(fakeModel(), parseSequence('walk:1,walk:4', CLASSES, 60), opts({ inPlace: true }));
    const r0 = rootAt(r.motion, 0);
    for (let t = 0; t < r.motion.frames; t += 7) {
      const rt = rootAt(r.motion, t);
      expect(Math.hypot(rt[0] - r0[0], rt[2] - r0[2])).toBeLessThan(1e-6);
    }
  });
  it('rejects bad steps and options with a clear error', async () => {
    await expect(composeSequence(fakeModel(), [], opts())).rejects.toThrow(/empty/);
    await expect(composeSequence(fakeModel(), [{ action: 0, seed: null, frames: 5 }], opts())).rejects.toThrow(/Step 1: frames must be 16 to 60/);
    await expect(composeSequence(fakeModel(), [{ action: 0, seed: null, frames: null }], opts({ candidates: 0 }))).rejects.toThrow(/Candidates must be 1 to 32/);
  });
});

const ID = 'bandai-1p';
describe.skipIf(!availableModelIds().includes(ID))(`sequence on ${ID} (WASM)`, () => {
  let model: ActFormerModel;
  let seq: SequenceModel;
  beforeAll(async () => {
    const { base, fetch } = diskFetch();
    model = await ActFormerModel.load({ baseUrl: base, id: ID, fetch, backend: 'wasm', getOrt: loadOrtWeb });
    seq = sequenceModel(model);
  });
  afterAll(async () => { await model?.dispose(); });

  it('composes whole-sequence motion with exact bones, seams within the clips\' own steps, deterministically', async () => {
    const steps = parseSequence('walk:3,bow,bye:5:40,run', model.meta.classes, 60);
    const partials: SequenceResult[] = [];
    const r = await composeSequence(seq, steps, opts({ candidates: 4 }), { onPartial: (p) => partials.push(p) });
    expect(r.motion.frames).toBe(56 + 56 + 40 + 56 - 3 * 8);
    expect(maxBoneError(r.motion, model.meta.limb_lengths)).toBeLessThan(2e-5);
    expect(r.steps.map((s) => s.seed)[0]).toBe(3);
    expect(r.steps[2].seed).toBe(5);
    // seams: the largest joint step across each transition within 2x the largest inside the clips
    const inside: number[] = [];
    for (let t = 1; t < r.motion.frames; t++) inside.push(jointStep(r.motion, t));
    const sorted = [...inside].sort((a, b) => a - b), p95 = sorted[Math.floor(0.95 * sorted.length)];
    for (const s of r.steps.slice(1)) {
      for (let t = s.start; t <= s.start + 8; t++) expect(jointStep(r.motion, t)).toBeLessThan(2 * p95);
    }
    // partial results grow step by step and agree with the final frames they already hold
    expect(partials.map((p) => p.steps.length)).toEqual([1, 2, 3]);
    const p2 = partials[1].motion;
    for (let i = 0; i < (p2.frames - 8) * J * 3; i += 97) expect(p2.joints[i]).toBe(r.motion.joints[i]);
    const again = await composeSequence(seq, steps, opts({ candidates: 4 }));
    expect(Buffer.from(again.motion.joints.buffer).equals(Buffer.from(r.motion.joints.buffer))).toBe(true);
  });

  it('candidate search lowers the seam cost against blending alone', async () => {
    let withSearch = 0, alone = 0;
    for (const text of ['walk,bow,bye', 'run,kick,punch', 'bow,walk-left,dance-short']) {
      const steps = parseSequence(text, model.meta.classes, 60);
      const r = await composeSequence(seq, steps, opts({ candidates: 8, seed: 11 }));
      for (const s of r.steps.slice(1)) { withSearch += s.cost; alone += s.cost0; }
      for (const s of r.steps.slice(1)) expect(s.cost).toBeLessThanOrEqual(s.cost0);
    }
    expect(withSearch).toBeLessThan(alone);
  });

  it('foot cleanup holds ankles still in contact and keeps every bone exact', async () => {
    const steps = parseSequence('walk:1,walk:2', model.meta.classes, 60);
    const plain = await composeSequence(seq, steps, opts());
    const clean = await composeSequence(seq, steps, opts({ footCleanup: true }));
    expect(maxBoneError(clean.motion, model.meta.limb_lengths)).toBeLessThan(2e-5);
    // skating: the ankles' horizontal speed over the frames where the plain motion has them
    // planted (within 3 cm of their lowest), the same frames for both
    const m0 = plain.motion;
    const planted = [14, 18].map((ankle) => {
      let low = Infinity;
      for (let t = 0; t < m0.frames; t++) low = Math.min(low, m0.joints[jointOffset(m0, 0, 0, t, ankle) + 1]);
      const frames: number[] = [];
      for (let t = 1; t < m0.frames; t++) if (m0.joints[jointOffset(m0, 0, 0, t, ankle) + 1] < low + 0.03) frames.push(t);
      return { ankle, frames };
    });
    const skate = (m: Motion) => {
      let sum = 0, n = 0;
      for (const { ankle, frames } of planted) {
        for (const t of frames) {
          const a = jointOffset(m, 0, 0, t - 1, ankle), b = jointOffset(m, 0, 0, t, ankle);
          sum += Math.hypot(m.joints[b] - m.joints[a], m.joints[b + 2] - m.joints[a + 2]);
          n++;
        }
      }
      return (sum / n) * m.fps;
    };
    // measured: 0.49 → 0.33 m/s (the ramps into and out of each hold still move the ankle)
    expect(skate(clean.motion)).toBeLessThan(0.8 * skate(plain.motion));
    // inside the detected contacts the ankle stands still
    let still = 0;
    const c = clean.motion;
    for (const { ankle, frames } of planted) {
      for (const t of frames) {
        const a = jointOffset(c, 0, 0, t - 1, ankle), b = jointOffset(c, 0, 0, t, ankle);
        if (Math.hypot(c.joints[b] - c.joints[a], c.joints[b + 2] - c.joints[a + 2]) < 1e-4) still++;
      }
    }
    expect(still).toBeGreaterThanOrEqual(20);
  });

  it('loops: the wrap from the last frame to the first is no larger than the steps inside', async () => {
    const r = await composeSequence(seq, parseSequence('walk:1,bow:2', model.meta.classes, 60), opts({ loop: true }));
    const m = r.motion;
    const steps: number[] = [];
    for (let t = 1; t < m.frames; t++) steps.push(jointStep(m, t));
    let wrap = 0;
    for (let j = 0; j < J; j++) {
      const a = jointOffset(m, 0, 0, m.frames - 1, j), b = jointOffset(m, 0, 0, 0, j);
      wrap = Math.max(wrap, Math.hypot(m.joints[b] - m.joints[a], m.joints[b + 1] - m.joints[a + 1], m.joints[b + 2] - m.joints[a + 2]));
    }
    expect(wrap).toBeLessThan(1.5 * Math.max(...steps));
  });
});

interface SequenceGolden {
  id: string;
  cases: { sequence: string; options: { seed: number; candidates: number; blend: number; tail?: number; loop: boolean; in_place: boolean; foot_cleanup: boolean };
    steps: { class_id: number; seed: number; frames: number }[]; joints: number[][][][] }[];
}

describe('sequence golden fixtures (Python vs onnxruntime-web WASM, <= 1e-4 m)', () => {
  const fixtures = sequenceFixtures().filter((g) => availableModelIds().includes(g.id));
  it('exist for every shipped model', () => {
    expect(fixtures.map((f) => f.id).sort()).toEqual([...availableModelIds()].sort());
  });
  it.each(fixtures.map((f) => [f.id, f.path]))('%s', async (id, path) => {
    const golden = JSON.parse(readFileSync(path, 'utf8')) as SequenceGolden;
    expect(golden.id).toBe(id);
    const meta = readMeta(id);
    const { base, fetch } = diskFetch();
    const model = await ActFormerModel.load({ baseUrl: base, id, fetch, backend: 'wasm', getOrt: loadOrtWeb, meta });
    try {
      for (const c of golden.cases) {
        const o = c.options;
        const r = await composeSequence(sequenceModel(model), parseSequence(c.sequence, meta.classes, meta.frames, o.blend), {
          seed: o.seed, candidates: o.candidates, blend: o.blend, tail: o.tail ?? DEFAULT_SEQUENCE_OPTIONS.tail, loop: o.loop, inPlace: o.in_place, footCleanup: o.foot_cleanup,
        });
        expect(r.steps.map((s) => [s.action, s.seed, s.frames])).toEqual(c.steps.map((s) => [s.class_id, s.seed, s.frames]));
        const m = r.motion;
        expect([m.persons, m.frames]).toEqual([c.joints.length, c.joints[0].length]);
        let worst = 0;
        c.joints.forEach((person, p) => {
          person.forEach((frame, t) => {
            frame.forEach((xyz, j) => {
              const o3 = jointOffset(m, 0, p, t, j);
              for (let k = 0; k < 3; k++) worst = Math.max(worst, Math.abs(m.joints[o3 + k] - xyz[k]));
            });
          });
        });
        expect(worst, `${id} ${c.sequence}`).toBeLessThanOrEqual(1e-4);
      }
    } finally {
      await model.dispose();
    }
  });
});
