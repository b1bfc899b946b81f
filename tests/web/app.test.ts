/** The app controller without a page: first state from the URL, load cancellation, merged requests, model words. */
import { describe, expect, it } from 'vitest';
import {
  AppController, Catalogue, describeModel, exportContext, initialState, layoutChanged, storageMemory,
  type LoadedModel, type LoadRequest,
} from '../../src/app';
import type { Backend, BackendChoice, BackendTrial, GenerateResult, ModelMeta, RuntimeUpgrade } from '../../src/model';
import { exportBaseName, motionToJson } from '../../src/exporters';
import { jointOffset, NTU_SKELETON } from '../../src/skeleton';
import { readParams } from '../../src/state';
import { readMeta } from './helpers';

const meta = (id: string, classes = ['walk', 'run', 'bow']): ModelMeta => ({
  ...readMeta('bandai-1p'), id, title: id.toUpperCase(),
  classes: classes.map((name, index) => ({ index, name, label: name[0].toUpperCase() + name.slice(1) })),
});

function catalogue(...entries: [string, ModelMeta | string][]) {
  const c = new Catalogue(entries.map(([id]) => id));
  for (const [id, m] of entries) c.entries.set(id, typeof m === 'string' ? { id, error: m } : { id, meta: m });
  return c;
}

/** A promise resolved from outside. */
function deferred<T>() {
  let resolve!: (v: T) => void, reject!: (e: unknown) => void;
  const promise = new Promise<T>((res, rej) => { resolve = res; reject = rej; });
  return { promise, resolve, reject };
}

/** A model whose runs resolve when the test says so, recording what they were asked. */
class FakeModel implements LoadedModel {
  trials = 0;
  async measureBackends(): Promise<BackendTrial> {
    this.trials++;
    this.backend = 'webgpu';
    return { adapter: 'test GPU', kind: 'hardware', batch: 1, wasmMs: 10, webgpuMs: 4, maxDiffM: 1e-6, chosen: 'webgpu', reason: 'WebGPU measured faster' };
  }
  readonly skeleton: LoadedModel['skeleton'] = {} as LoadedModel['skeleton'];
  readonly sizeBytes = 1000;
  readonly fp16 = false;
  backend: Backend = 'wasm';
  backendReason = 'test';
  disposed = false;
  runs: { classId: number; seed: number; batch: number; backend: Backend; done: ReturnType<typeof deferred<void>> }[] = [];
  autoResolve = true;
  constructor(readonly meta: ModelMeta) {}
  get id() { return this.meta.id; }
  async generate(classId: number, seed: number, batch = 1): Promise<GenerateResult> {
    const done = deferred<void>();
    this.runs.push({ classId, seed, batch, backend: this.backend, done });
    if (this.autoResolve) done.resolve();
    await done.promise;
    const motion = { batch, persons: this.meta.persons, frames: this.meta.frames, classId, seeds: [seed], fps: 30 };
    return { motion, ms: 1, runMs: 1, backend: this.backend } as unknown as GenerateResult;
  }
  async setBackend(choice: BackendChoice) { this.backend = choice === 'webgpu' || choice === 'js' ? choice : 'wasm'; return this.backend; }
  async dispose() { this.disposed = true; }
}

/** Opens on the JavaScript runtime and moves to WASM in leaveJavaScript(), as ActFormerModel does. */
class JsFirstModel extends FakeModel {
  upgrades = 0;
  constructor(meta: ModelMeta, private diff: number) {
    super(meta);
    this.backend = 'js';
  }
  async leaveJavaScript(): Promise<RuntimeUpgrade | null> {
    if (this.backend !== 'js') return null;
    this.upgrades++;
    this.backend = 'wasm';
    return { jsMs: 50, wasmMs: 5, maxDiffM: this.diff, chosen: 'wasm', reason: 'WASM: faster' };
  }
}

describe('initial state from the URL', () => {
  const cat = catalogue(['bandai-1p', meta('bandai-1p')], ['cmu-2p', meta('cmu-2p', ['salsa'])], ['broken', 'HTTP 404']);

  it('resolves every parameter, the action against the chosen model', () => {
    const { state, notices } = initialState(readParams('?model=cmu-2p&action=salsa&seed=9&n=3&backend=wasm&fp16=0'), cat, () => 1);
    expect(state).toEqual({ model: 'cmu-2p', action: 0, seed: 9, variations: 3, backend: 'wasm', fp16: false, sequence: '', seqLoop: false, seqInPlace: false, seqFeet: false });
    expect(notices).toEqual([]);
    expect(initialState(readParams('?model=bandai-1p&action=bow'), cat, () => 1).state.action).toBe(2);
  });

  it('gives one notice per bad value and falls back to the first usable model', () => {
    const { state, notices } = initialState(readParams('?model=nope&action=moonwalk&seed=x&n=99&backend=cuda'), cat, () => 5);
    expect(state).toMatchObject({ model: 'bandai-1p', action: 0, seed: 5, variations: 8, backend: 'auto', fp16: true });
    expect(notices).toHaveLength(5);
    expect(notices.filter((n) => /Variations/.test(n))).toHaveLength(1);
    expect(notices[0]).toMatch(/nope/);
  });

  it('starts on the first usable model when the first listed one is broken', () => {
    const broken = catalogue(['broken', 'HTTP 404'], ['cmu-2p', meta('cmu-2p', ['salsa'])]);
    expect(initialState(readParams(''), broken, () => 1).state.model).toBe('cmu-2p');
  });
});

describe('model loading', () => {
  it('a newer request cancels the older load, whose model is disposed when it still arrives', async () => {
    const cat = catalogue(['a', meta('a')], ['b', meta('b')]);
    const pending = new Map<string, ReturnType<typeof deferred<LoadedModel>>>();
    const signals = new Map<string, AbortSignal>();
    const app = new AppController(cat, (req: LoadRequest) => {
      const d = deferred<LoadedModel>();
      pending.set(req.id, d);
      signals.set(req.id, req.signal);
      return d.promise;
    });
    const first = app.selectModel('a');
    const second = app.selectModel('b');
    expect(signals.get('a')!.aborted).toBe(true);
    expect(app.loadingId).toBe('b');
    const modelB = new FakeModel(meta('b'));
    pending.get('b')!.resolve(modelB);
    expect(await second).toBe(true);
    const modelA = new FakeModel(meta('a'));
    pending.get('a')!.resolve(modelA);
    expect(await first).toBe(false);
    expect(app.model).toBe(modelB);
    expect(modelA.disposed).toBe(true);
    expect(app.loadingId).toBeNull();
  });

  it('does not reload the loaded model, reloads when fp16 changes, disposes the old one', async () => {
    const cat = catalogue(['a', meta('a')]);
    const loads: LoadRequest[] = [];
    const app = new AppController(cat, async (req) => { loads.push(req); return new FakeModel(meta('a')); });
    expect(await app.selectModel('a')).toBe(true);
    expect(await app.selectModel('a')).toBe(true);
    expect(loads).toHaveLength(1);
    const old = app.model as FakeModel;
    app.state.fp16 = false;
    expect(await app.selectModel('a')).toBe(true);
    expect(loads.map((l) => l.allowFp16)).toEqual([true, false]);
    expect(old.disposed).toBe(true);
  });

  it('a failed load reports an error with a retry that loads again; missing metadata says why', async () => {
    const cat = catalogue(['a', meta('a')], ['gone', 'HTTP 404']);
    const errors: (string | null)[] = [];
    let retry: (() => void) | undefined;
    let fail = true;
    const app = new AppController(cat, async () => {
      if (fail) throw new Error('network down');
      return new FakeModel(meta('a'));
    }, { error: (m, r) => { errors.push(m); if (r) retry = r; } });
    expect(await app.selectModel('a')).toBe(false);
    expect(errors.at(-1)).toMatch(/network down/);
    fail = false;
    retry!();
    await new Promise((r) => setTimeout(r, 0));
    await app.idle();
    expect(app.model?.id).toBe('a');
    expect(app.last).not.toBeNull();
    expect(await app.selectModel('gone')).toBe(false);
    expect(errors.at(-1)).toMatch(/gone.*HTTP 404/);
  });

  it('keeps the action when the new model has it, resets it when not', async () => {
    const cat = catalogue(['a', meta('a')], ['one', meta('one', ['salsa'])]);
    const app = new AppController(cat, async (req) => new FakeModel(req.meta));
    app.state.action = 2;
    await app.selectModel('a');
    expect(app.state.action).toBe(2);
    await app.selectModel('one');
    expect(app.state.action).toBe(0);
  });
});

describe('generation requests', () => {
  async function ready() {
    const cat = catalogue(['a', meta('a')]);
    const model = new FakeModel(meta('a'));
    const results: GenerateResult[] = [];
    const app = new AppController(cat, async () => model, { result: (r) => results.push(r) });
    await app.selectModel('a');
    return { app, model, results };
  }

  it('requests made during a run merge into one more run with the latest state', async () => {
    const { app, model, results } = await ready();
    model.autoResolve = false;
    const first = app.generate();
    for (const seed of [1, 2, 3, 4]) { app.state.seed = seed; void app.generate(); }
    expect(model.runs).toHaveLength(1);
    model.runs[0].done.resolve();
    await new Promise((r) => setTimeout(r, 0));
    expect(model.runs).toHaveLength(2);
    expect(model.runs[1].seed).toBe(4);
    model.runs[1].done.resolve();
    await first;
    await app.idle();
    expect(model.runs).toHaveLength(2);
    expect(results.map((r) => r.motion.seeds[0])).toEqual([0, 4]);
    expect(app.last?.motion.seeds).toEqual([4]);
  });

  it('drops a run whose model was replaced meanwhile, and does not run while a model loads', async () => {
    const { app, model, results } = await ready();
    model.autoResolve = false;
    const run = app.generate();
    const next = deferred<LoadedModel>();
    const cat2 = app.catalogue;
    cat2.ids.push('b');
    cat2.entries.set('b', { id: 'b', meta: meta('b') });
    (app as unknown as { load: () => Promise<LoadedModel> }).load = () => next.promise;
    const switching = app.selectModel('b');
    const merged = app.generate();                        // merged into the run in flight
    model.runs[0].done.resolve();
    await run;
    await merged;
    expect(model.runs).toHaveLength(1);                   // no run while the new model loads
    expect(results).toHaveLength(0);                      // the old model's motion is not shown
    next.resolve(new FakeModel(meta('b')));
    await switching;
    await app.generate();
    expect(results.map((r) => r.motion.classId)).toHaveLength(1);
    expect(app.model?.id).toBe('b');
  });

  it('knows when the motion on screen is not what the state says, and says which', async () => {
    const { app } = await ready();
    expect(app.staleReason()).toBeNull();                 // nothing shown yet
    await app.generate();
    expect(app.shown).toEqual({ model: 'a', action: 0, seed: 0, variations: 1, sequence: '' });
    expect(app.staleReason()).toBeNull();
    app.state.seed = 7;
    app.state.action = 2;
    expect(app.staleReason()).toBe('Showing A: Walk, seed 0 — not yet A: Bow, seed 7.');
    app.state.variations = 3;
    expect(app.staleReason()).toMatch(/not yet A: Bow, seed 7 ×3/);
    await app.generate();
    expect(app.staleReason()).toBeNull();
  });

  it('tells whether the layout changed', () => {
    const r = (batch: number, persons: number) => ({ motion: { batch, persons } }) as unknown as GenerateResult;
    expect(layoutChanged(null, r(1, 1))).toBe(true);
    expect(layoutChanged(r(1, 1), r(1, 1))).toBe(false);
    expect(layoutChanged(r(1, 1), r(3, 1))).toBe(true);
    expect(layoutChanged(r(1, 1), r(1, 2))).toBe(true);
  });
});

describe('backend by measurement', () => {
  const mapStorage = () => {
    const m = new Map<string, string>();
    return { getItem: (k: string) => m.get(k) ?? null, setItem: (k: string, v: string) => { m.set(k, v); }, m };
  };

  it('in automatic mode measures once after the first motion, remembers it, and loads the chosen backend next time', async () => {
    const storage = mapStorage();
    const cat = catalogue(['a', meta('a')]);
    const loads: LoadRequest[] = [];
    const models: FakeModel[] = [];
    const trials: BackendTrial[] = [];
    const make = () => new AppController(cat, async (req) => {
      loads.push(req);
      const m = new FakeModel(req.meta);
      models.push(m);
      return m;
    }, { trial: (t) => trials.push(t) }, storageMemory(storage));
    const app = make();
    await app.selectModel('a');
    expect(loads[0].backend).toBe('auto');                 // WASM first
    await app.generate();
    await app.measure();
    await app.generate();
    expect(models[0].trials).toBe(1);                      // once per model file
    expect(app.trial?.chosen).toBe('webgpu');
    expect([...storage.m.keys()]).toEqual([`actformer:backend:${AppController.memoryKey(meta('a'), true)}`]);
    const again = make();                                  // a later visit
    await again.selectModel('a');
    expect(loads[1].backend).toBe('webgpu');
    await again.generate();
    expect(models[1].trials).toBe(0);
    expect(trials.map((t) => t.chosen)).toEqual(['webgpu', 'webgpu']);
  });

  it('a model opened on the JavaScript runtime moves to onnxruntime after the first motion, even with a remembered trial', async () => {
    const storage = mapStorage();
    const cat = catalogue(['a', meta('a')]);
    const loads: LoadRequest[] = [];
    const models: JsFirstModel[] = [];
    const make = (diff: number) => new AppController(cat, async (req) => {
      loads.push(req);
      const m = new JsFirstModel(req.meta, diff);
      models.push(m);
      return m;
    }, {}, storageMemory(storage));
    const app = make(1e-6);
    await app.selectModel('a');
    expect(loads[0].jsFirst).toBe(true);
    await app.generate();
    expect(models[0].runs.map((r) => r.backend)).toEqual(['js']);
    await app.measure();
    expect(models[0].upgrades).toBe(1);
    expect(app.upgrade?.chosen).toBe('wasm');
    expect(models[0].trials).toBe(1);                        // then WebGPU is timed, from WASM
    // a later visit remembers WASM: still JavaScript first, moved on, no second WebGPU trial
    storage.setItem(`actformer:backend:${AppController.memoryKey(meta('a'), true)}`, JSON.stringify({ ...app.trial, chosen: 'wasm' }));
    const again = make(1e-6);
    await again.selectModel('a');
    expect(loads[1]).toMatchObject({ backend: 'auto', jsFirst: true });
    await again.generate();
    await again.measure();
    expect(models[1].upgrades).toBe(1);
    expect(models[1].trials).toBe(0);
    expect(models[1].backend).toBe('wasm');
    // the runtimes disagree: the motion is made again on the checked runtime
    storage.m.clear();
    const odd = make(0.01);
    await odd.selectModel('a');
    await odd.generate();
    await odd.measure();
    await odd.idle();
    expect(models[2].runs.map((r) => r.backend)).toEqual(['js', 'wasm']);
    // a manual backend never starts on JavaScript
    const manual = make(0);
    manual.state.backend = 'wasm';
    await manual.selectModel('a');
    expect(loads[3]).toMatchObject({ backend: 'wasm', jsFirst: false });
  });

  it('a manual backend is not measured; unreadable memory counts as none', async () => {
    const storage = mapStorage();
    storage.setItem(`actformer:backend:${AppController.memoryKey(meta('a'), true)}`, '{not json');
    const cat = catalogue(['a', meta('a')]);
    const models: FakeModel[] = [];
    const app = new AppController(cat, async (req) => { const m = new FakeModel(req.meta); models.push(m); return m; }, {}, storageMemory(storage));
    app.state.backend = 'wasm';
    await app.selectModel('a');
    await app.generate();
    await app.measure();
    expect(models[0].trials).toBe(0);
    expect(app.trial).toBeNull();
  });
});

describe('words about a model', () => {
  it('puts the FID beside its held-out floor and names the data', () => {
    const m = readMeta('bandai-1p');
    const text = describeModel(m);
    const ev = m.evaluation as { generated: { fid_heldout: { mean: number } }; real: { fid_heldout: { mean: number } } };
    expect(text.info).toContain(`motion quality score ${ev.generated.fid_heldout.mean.toFixed(1)}, where real motion scores ${ev.real.fid_heldout.mean.toFixed(1)} (lower is better)`);
    expect(text.info).toContain('16 actions');
    expect(text.infoTitle).toMatch(/FID .*never saw.*held-out floor/);
    expect(describeModel({ ...m, classes: m.classes.slice(0, 1) }).info).toContain(' 1 action ');
    expect(text.credit).toContain(m.dataset!.name!);
  });

  it('says nothing about quality when there is no evaluation', () => {
    const text = describeModel({ ...meta('x'), evaluation: undefined, training: { steps: 0 } });
    expect(text.info).not.toMatch(/score/);
    expect(text.info).toContain('untrained');
    expect(text.infoTitle).not.toMatch(/FID/);
  });

  it('gives the exporters the class and the attribution', () => {
    const m = meta('a');
    const ctx = exportContext({ meta: m, skeleton: {} as LoadedModel['skeleton'] }, 1);
    expect(ctx).toMatchObject({ modelId: 'a', className: 'run', classLabel: 'Run' });
    expect(ctx.attribution).toContain(m.dataset!.name!);
  });
});

describe('sequences in the controller', () => {
  /** A model whose clips are a standing figure (every direction straight up) drifting with the seed. */
  class FigureModel extends FakeModel {
    override readonly skeleton = NTU_SKELETON;
    override async generate(classId: number, seed: number, batch = 1): Promise<GenerateResult> {
      const r = await super.generate(classId, seed, batch);
      const P = this.meta.persons, T = this.meta.frames, J = 25;
      const joints = new Float32Array(batch * P * T * J * 3);
      for (let b = 0; b < batch; b++) {
        for (let p = 0; p < P; p++) {
          for (let t = 0; t < T; t++) {
            const m = { persons: P, frames: T, numJoints: J };
            for (const j of NTU_SKELETON.fkOrder) {
              const o = jointOffset(m, b, p, t, j);
              const par = NTU_SKELETON.parents[j];
              if (par < 0) { joints[o] = (seed + b) % 3 + 0.01 * t; joints[o + 1] = 0.9; joints[o + 2] = p; continue; }
              const q = jointOffset(m, b, p, t, par), L = this.meta.limb_lengths[j];
              joints[o] = joints[q] + (j === 12 || j === 4 ? L : j === 16 || j === 8 ? -L : 0);
              joints[o + 1] = joints[q + 1] + (j === 12 || j === 4 || j === 16 || j === 8 ? 0 : L);
              joints[o + 2] = joints[q + 2];
            }
          }
        }
      }
      return { ...r, motion: { ...r.motion, joints, numJoints: J, seeds: Array.from({ length: batch }, (_, b) => seed + b) } };
    }
  }

  it('shows the first step at once, then the whole sequence; the view is stale when the sequence changes', async () => {
    const m = meta('a');
    const shown: { frames: number; complete?: boolean }[] = [];
    const app = new AppController(catalogue(['a', m]), async () => new FigureModel(m), {
      result: (r) => shown.push({ frames: r.motion.frames, complete: r.sequence?.complete }),
    });
    app.state.sequence = 'walk:1,run,bow:2:40';
    await app.selectModel('a');
    await app.generate();
    expect(shown).toEqual([
      { frames: 56, complete: false }, { frames: 56 + 56 - 8, complete: false }, { frames: 56 + 56 + 40 - 16, complete: true },
    ]);
    expect(app.last?.sequence?.steps.map((s) => s.seed)).toEqual([1, expect.any(Number), 2]);
    expect(app.staleReason()).toBeNull();
    app.state.seqLoop = true;
    expect(app.staleReason()).toMatch(/^Showing the sequence walk:1,run,bow:2:40, seed 0 — not yet the sequence walk:1,run,bow:2:40 loop, seed 0\.$/);
    // single-clip controls do not make a sequence stale
    app.state.seqLoop = false;
    app.state.action = 2;
    expect(app.staleReason()).toBeNull();
  });

  it('a sequence opened on the JavaScript runtime moves to onnxruntime once its first step is shown', async () => {
    const m = meta('a');
    class JsFigureModel extends FigureModel {
      upgrades = 0;
      constructor(meta0: ModelMeta) { super(meta0); this.backend = 'js'; }
      // a run takes a while, as in a worker
      override async generate(classId: number, seed: number, batch = 1): Promise<GenerateResult> {
        const backend = this.backend;
        await new Promise((r) => setTimeout(r, 2));
        const r = await super.generate(classId, seed, batch);
        return { ...r, backend };
      }
      async leaveJavaScript(): Promise<RuntimeUpgrade | null> {
        if (this.backend !== 'js') return null;
        this.upgrades++;
        this.backend = 'wasm';
        return { jsMs: 50, wasmMs: 5, maxDiffM: 1e-6, chosen: 'wasm', reason: 'WASM: faster' };
      }
    }
    let model!: JsFigureModel;
    const app = new AppController(catalogue(['a', m]), async () => (model = new JsFigureModel(m)));
    app.state.sequence = 'walk:1,run,bow:2,walk,run,bow';
    await app.selectModel('a');
    await app.generate();
    await app.idle();
    expect(model.upgrades).toBe(1);
    const backends = model.runs.map((r) => r.backend);
    expect(backends[0]).toBe('js');
    expect(backends.at(-1)).not.toBe('js');
    expect(backends.filter((b) => b === 'js').length).toBeLessThanOrEqual(2);   // at most the step already queued
    expect(app.last?.backend).not.toBe('js');
  });

  it('a sequence that cannot be made leaves the motion on screen and says why', async () => {
    const m = meta('a');
    const notices: string[] = [];
    const app = new AppController(catalogue(['a', m]), async () => new FigureModel(m), { notice: (t) => notices.push(t) });
    await app.selectModel('a');
    await app.generate();
    const before = app.last;
    app.state.sequence = 'walk,jump';
    await app.generate();
    expect(app.last).toBe(before);
    expect(notices.at(-1)).toMatch(/The sequence could not be made: Step 2 \(“jump”\): unknown action “jump”/);
  });

  it('exports name the sequence and carry its steps', async () => {
    const m = meta('a');
    const app = new AppController(catalogue(['a', m]), async () => new FigureModel(m));
    app.state.sequence = 'walk:1,bow:3';
    await app.selectModel('a');
    await app.generate();
    const seq = app.last!.sequence!;
    const ctx = exportContext(app.model!, 0, seq);
    expect(ctx.sequence?.steps.map((s) => [s.class_name, s.seed, s.frames, s.start])).toEqual([['walk', 1, 56, 0], ['bow', 3, 56, 48]]);
    expect(exportBaseName(ctx, app.last!.motion)).toBe('a_sequence_walk-bow_seed1');
    expect(JSON.parse(motionToJson(app.last!.motion, ctx)).sequence.text).toBe('walk:1,bow:3');
  });
});
