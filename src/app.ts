/**
 * The app's logic without a page: which model is loaded (a newer request cancels an older load),
 * generation requests merged while one runs, the first state from the URL, and the words the page
 * shows about a model. web/main.ts binds this to the DOM; the unit tests drive it directly.
 */
import type { ExportContext } from './exporters';
import {
  BACKEND_AGREEMENT_M, errorText, formatBytes, ModelLoadError,
  type Backend, type BackendChoice, type BackendEvent, type BackendTrial, type GenerateResult, type ModelMeta, type Progress,
  type RuntimeUpgrade,
} from './model';
import {
  composeSequence, DEFAULT_SEQUENCE_OPTIONS, parseSequence, sequenceModel, type ChosenStep, type SequenceOptions,
} from './sequence';
import type { Motion, Skeleton } from './skeleton';
import {
  resolveAction, resolveBackend, resolveModel, resolveSeed, resolveSequence, resolveVariations, type AppState, type RawParams,
} from './state';

/** What the controller needs of a loaded model (ActFormerModel has it; tests pass fakes). */
export interface LoadedModel {
  readonly id: string;
  readonly meta: ModelMeta;
  readonly skeleton: Skeleton;
  readonly sizeBytes: number;
  readonly fp16: boolean;
  backend: Backend;
  backendReason: string;
  generate(classId: number, seed: number, batch?: number): Promise<GenerateResult>;
  setBackend(choice: BackendChoice): Promise<Backend>;
  dispose(): Promise<void>;
  /** Move from the JavaScript runtime of the first motion to onnxruntime (ActFormerModel has it). */
  leaveJavaScript?(classId: number, seed: number): Promise<RuntimeUpgrade | null>;
  /** Time WebGPU against WASM and switch when WebGPU is faster and agrees (ActFormerModel has it). */
  measureBackends?(classId: number, seed: number, batch?: number): Promise<BackendTrial>;
  /** The WebGPU device in use, if any (the browser tests destroy it to test the fall-back). */
  webgpuDevice?(): Promise<{ destroy(): void; lost: Promise<unknown> } | null>;
}

export interface LoadRequest {
  id: string;
  meta: ModelMeta;
  backend: BackendChoice;
  allowFp16: boolean;
  /** Automatic mode: first motion on the JavaScript runtime, onnxruntime after (measure()). */
  jsFirst: boolean;
  signal: AbortSignal;
  onProgress: (p: Progress) => void;
  onBackendChange: (e: BackendEvent) => void;
  onNotice: (text: string) => void;
}

/** How the page hears about what the controller does. Every callback is optional. */
export interface AppEvents {
  /** A load or a run started (true) or ended (false). */
  busy?(busy: boolean): void;
  /** Load progress of the file being fetched; null when the load is over. */
  progress?(p: Progress | null, file: string): void;
  /** The model in use changed (null while a new one loads). */
  model?(model: LoadedModel | null): void;
  /**
   * A new motion from the current state, and the one it replaces (null for the first). A
   * sequence reports each time a step is in (r.sequence.complete false until the last).
   */
  result?(r: ShownResult, previous: ShownResult | null): void;
  /** A failure to show with a retry button; null clears it. */
  error?(message: string | null, retry?: () => void): void;
  notice?(text: string, level: 'warn' | 'info' | 'error'): void;
  backend?(e: BackendEvent): void;
  /** The automatic backend measurement of the loaded model finished (or was remembered). */
  trial?(t: BackendTrial): void;
  log?(kind: string, text: string): void;
}

/** Where the automatic backend choice is remembered per model file (localStorage in the page). */
export interface BackendMemory {
  get(key: string): BackendTrial | null;
  set(key: string, trial: BackendTrial): void;
}

/** A BackendMemory over a Storage (localStorage); unreadable entries count as none. */
export function storageMemory(storage: Pick<Storage, 'getItem' | 'setItem'> | null): BackendMemory {
  const prefix = 'actformer:backend:';
  return {
    get: (key) => {
      try {
        const v = JSON.parse(storage?.getItem(prefix + key) ?? 'null') as BackendTrial | null;
        return v && (v.chosen === 'wasm' || v.chosen === 'webgpu') ? v : null;
      } catch {
        return null;
      }
    },
    set: (key, trial) => {
      try {
        storage?.setItem(prefix + key, JSON.stringify(trial));
      } catch {
        /* storage full or disabled: the next visit measures again */
      }
    },
  };
}

export interface CatalogueEntry { id: string; meta?: ModelMeta; error?: string }

/** The models listed in the manifest, in order, with their metadata or why it failed to load. */
export class Catalogue {
  readonly entries = new Map<string, CatalogueEntry>();
  constructor(readonly ids: string[] = []) {
    for (const id of ids) this.entries.set(id, { id });
  }
  meta(id: string): ModelMeta | undefined { return this.entries.get(id)?.meta; }
  /** The ids whose metadata loaded. */
  usable(): string[] { return this.ids.filter((id) => this.meta(id)); }
}

/**
 * The first state from the URL's parameters: unknown or malformed values fall back to defaults,
 * each with one notice. The action is resolved against the chosen model's classes.
 */
export function initialState(params: RawParams, catalogue: Catalogue, randomSeed: () => number): { state: AppState; notices: string[] } {
  const notices: string[] = [];
  const take = <T>(r: { value: T; notice?: string }) => { if (r.notice) notices.push(r.notice); return r.value; };
  const usable = catalogue.usable();
  const model = take(resolveModel(params.model, catalogue.ids, usable[0] ?? catalogue.ids[0] ?? ''));
  const meta = catalogue.meta(model);
  const action = meta ? take(resolveAction(params.action, meta.classes, 0)) : 0;
  const seed = take(resolveSeed(params.seed, randomSeed));
  const variations = take(resolveVariations(params.n));
  const backend = take(resolveBackend(params.backend));
  const sequence = meta ? take(resolveSequence(params.seq, meta.classes, meta.frames)) : '';
  return {
    state: {
      model, action, seed, variations: sequence ? 1 : variations, backend, fp16: params.fp16 !== '0',
      sequence, seqLoop: params.sloop === '1', seqInPlace: params.inplace === '1', seqFeet: params.feet === '1',
    },
    notices,
  };
}

const plural = (n: number, word: string) => `${n.toLocaleString()} ${word}${n === 1 ? '' : 's'}`;

/**
 * The words the page shows about a model, in plain language: an info line, its details (the
 * tooltip: what the score is and its reference) and the data credit.
 */
export function describeModel(meta: ModelMeta): { info: string; infoTitle: string; credit: string } {
  const persons = plural(meta.persons, 'person');
  const secs = (meta.frames / meta.fps).toFixed(1);
  const steps = meta.training?.steps;
  const train = steps ? ` · trained ${plural(steps, 'step')}` : steps === 0 ? ' · untrained' : '';
  // the headline number, always beside the reference it must be read against: real held-out
  // takes scored against disjoint real takes (protocol v2), never a set compared with itself
  const ev = meta.evaluation ?? {};
  const fid = ev.generated?.fid_heldout?.mean, floor = ev.real?.fid_heldout?.mean;
  let score = '', details = '';
  if (typeof fid === 'number' && typeof floor === 'number') {
    const n = ev.protocol?.class_names?.length;
    score = ` · motion quality score ${fid.toFixed(1)}, where real motion scores ${floor.toFixed(1)} (lower is better)`;
    details = `Motion quality score: the FID between features of generated clips and of real takes the model never saw${n ? ` (${plural(n, 'action')})` : ''}; lower is better. Its yardstick is the held-out floor: real takes scored against other unseen real takes give ${floor.toFixed(1)}, so this model is at ${(fid / floor).toFixed(1)}× that floor.`;
  }
  const sigma = meta.postprocess?.smooth_root_sigma_frames;
  if (sigma) details += `${details ? ' ' : ''}The root trajectory is smoothed inside the model (Gaussian, σ ${sigma} frames).`;
  const d = meta.dataset ?? {};
  const licence = d.licence ?? d.license;
  return {
    info: `${persons} · ${secs} s clips at ${meta.fps} fps · ${plural(meta.classes.length, 'action')}${train}${score}`,
    infoTitle: details,
    credit: `Motion data: ${d.name ?? 'unknown dataset'}${d.attribution ? ` — ${d.attribution}` : ''}${licence ? ` (licence: ${licence})` : ''}.`,
  };
}

/** What the exporters need to name and annotate a download of the model's motion. */
export function exportContext(model: Pick<LoadedModel, 'meta' | 'skeleton'>, classId: number, sequence?: SequenceInfo): ExportContext {
  const meta = model.meta;
  const c = meta.classes[classId];
  const d = meta.dataset;
  return {
    modelId: meta.id, modelTitle: meta.title, className: c?.name, classLabel: c?.label,
    skeleton: model.skeleton, limbLengths: meta.limb_lengths,
    attribution: d ? [d.name, d.attribution, d.licence ?? d.license].filter(Boolean).join(' — ') : undefined,
    sequence: sequence && {
      text: sequence.text,
      options: sequence.options,
      steps: sequence.steps.map((s) => ({
        class_id: s.action, class_name: meta.classes[s.action]?.name, seed: s.seed, frames: s.frames, start: s.start, pinned: s.pinned,
      })),
    },
  };
}

/** The sequence a motion was composed from. */
export interface SequenceInfo {
  text: string;
  options: SequenceOptions;
  steps: ChosenStep[];
  /** False while later steps are still being generated. */
  complete: boolean;
  /** Model runs so far (one per step; an unpinned step's candidates share one batched run). */
  runs?: number;
}

/** A motion on screen: a model run, or a composed sequence (then `sequence` is set). */
export interface ShownResult extends GenerateResult { sequence?: SequenceInfo }

/** The sequence options of a state. */
export function sequenceOptions(state: AppState): SequenceOptions {
  return { ...DEFAULT_SEQUENCE_OPTIONS, seed: state.seed, loop: state.seqLoop, inPlace: state.seqInPlace, footCleanup: state.seqFeet };
}

/** Whether a new motion is laid out differently (another batch size or person count) from the previous. */
export function layoutChanged(previous: ShownResult | null, r: ShownResult): boolean {
  return !previous || previous.motion.batch !== r.motion.batch || previous.motion.persons !== r.motion.persons;
}

/** What a motion on screen was generated from (sequence: its text and options, '' for a clip). */
export interface ShownState { model: string; action: number; seed: number; variations: number; sequence?: string }

/** The part of a state that decides the motion. */
export function shownState(s: AppState): ShownState {
  const seq = s.sequence ? `${s.sequence}${s.seqLoop ? ' loop' : ''}${s.seqInPlace ? ' in place' : ''}${s.seqFeet ? ' feet' : ''}` : '';
  return { model: s.model, action: s.action, seed: s.seed, variations: s.variations, sequence: seq };
}

/**
 * Why the motion on screen is not what the controls and the URL say, in words for the page, or
 * null when it is. `shown` is what produced the motion, `state` the current controls.
 */
export function staleReason(shown: ShownState | null, state: ShownState, label: (model: string, action: number) => string): string | null {
  if (!shown) return null;
  const seqOf = (s: ShownState) => s.sequence ?? '';
  const same = shown.model === state.model && shown.seed === state.seed && seqOf(shown) === seqOf(state)
    && (seqOf(state) !== '' || (shown.action === state.action && shown.variations === state.variations));
  if (same) return null;
  const what = (s: ShownState) => seqOf(s)
    ? `the sequence ${seqOf(s)}, seed ${s.seed}`
    : `${label(s.model, s.action)}, seed ${s.seed}${s.variations > 1 ? ` ×${s.variations}` : ''}`;
  return `Showing ${what(shown)} — not yet ${what(state)}.`;
}

export type Loader = (req: LoadRequest) => Promise<LoadedModel>;

/**
 * State, the loaded model and the last motion. A model load started while another runs cancels
 * the older one (its result, if it still arrives, is disposed); generate() while a run is in
 * flight merges into one more run with the state as it is then, so rapid clicks cost at most one
 * extra run and the last state always wins.
 */
export class AppController {
  readonly state: AppState = {
    model: '', action: 0, seed: 0, variations: 1, backend: 'auto', fp16: true,
    sequence: '', seqLoop: false, seqInPlace: false, seqFeet: false,
  };
  model: LoadedModel | null = null;
  /** The id being loaded, or null. */
  loadingId: string | null = null;
  last: ShownResult | null = null;
  /** The state `last` was generated from (null before the first motion). */
  shown: ShownState | null = null;
  private loadedWithFp16 = true;
  private loadAbort: AbortController | null = null;
  private generation = 0;
  private pending = false;
  private running: Promise<void> | null = null;
  /** The backend measurement of the loaded model, once done or remembered. */
  trial: BackendTrial | null = null;
  /** How the loaded model moved from the JavaScript runtime to onnxruntime (automatic mode). */
  upgrade: RuntimeUpgrade | null = null;
  private measuring: Promise<BackendTrial | null> | null = null;

  constructor(
    readonly catalogue: Catalogue, private load: Loader, private events: AppEvents = {},
    private memory: BackendMemory = storageMemory(null),
  ) {}

  /** The key the backend choice of a model file is remembered under. */
  static memoryKey(meta: ModelMeta, fp16: boolean): string {
    const file = fp16 && meta.onnx_fp16 ? meta.onnx_fp16 : meta.onnx;
    return `${meta.id}:${file.sha256.slice(0, 16)}`;
  }

  /**
   * Make `id` the current model and load it unless it is already loaded with the current fp16
   * choice. Resolves true when it is ready, false when it failed or a newer request replaced it.
   */
  async selectModel(id: string): Promise<boolean> {
    const ev = this.events;
    const entry = this.catalogue.entries.get(id);
    this.state.model = id;
    if (!entry?.meta) {
      ev.error?.(`Model “${id}” cannot be used: ${entry?.error ?? 'its metadata is missing'}.`);
      return false;
    }
    const meta = entry.meta;
    if (this.state.action >= meta.classes.length) this.state.action = 0;
    if (this.model?.id === id && this.loadedWithFp16 === this.state.fp16) return true;
    this.loadAbort?.abort();
    const abort = new AbortController();
    this.loadAbort = abort;
    this.loadingId = id;
    ev.error?.(null);
    ev.busy?.(true);
    const old = this.model;
    this.model = null;
    ev.model?.(null);
    let lastPhase = '';
    let file = this.state.fp16 && meta.onnx_fp16 ? meta.onnx_fp16.file : meta.onnx.file;
    const fp16 = this.state.fp16;
    // automatic choice: WASM first unless a measurement of this file chose WebGPU before
    const remembered = this.state.backend === 'auto' ? this.memory.get(AppController.memoryKey(meta, fp16)) : null;
    this.trial = remembered;
    this.upgrade = null;
    this.measuring = null;
    const backend: BackendChoice = remembered?.chosen === 'webgpu' ? 'webgpu' : this.state.backend;
    try {
      const loaded = await this.load({
        id, meta, backend, allowFp16: fp16, jsFirst: backend === 'auto', signal: abort.signal,
        onProgress: (p) => {
          if (this.loadAbort !== abort) return;
          if (p.phase !== lastPhase) ev.log?.('load-phase', `${id}: ${p.phase}`);
          lastPhase = p.phase;
          ev.progress?.(p, file);
        },
        onBackendChange: (e) => this.onBackendChange(e),
        onNotice: (text) => { ev.notice?.(text, 'warn'); file = meta.onnx.file; },
      });
      if (this.loadAbort !== abort) { void loaded.dispose(); return false; }
      void old?.dispose();
      this.model = loaded;
      this.loadedWithFp16 = fp16;
      if (remembered) ev.trial?.(remembered);
      ev.log?.('model', `${id} loaded (${formatBytes(loaded.sizeBytes)}, ${loaded.backend})`);
      return true;
    } catch (e) {
      if (this.loadAbort !== abort) return false;
      void old?.dispose();
      const msg = e instanceof ModelLoadError ? e.message : `Loading failed: ${errorText(e)}`;
      ev.log?.('load-error', msg);
      ev.error?.(msg, () => void this.retry());
      return false;
    } finally {
      if (this.loadAbort === abort) {
        this.loadingId = null;
        ev.progress?.(null, file);
        ev.busy?.(false);
        ev.model?.(this.model);
      }
    }
  }

  /** Load the current model again and generate (the error's retry button). */
  async retry(): Promise<void> {
    this.events.error?.(null);
    if (await this.selectModel(this.state.model)) await this.generate();
  }

  /** Generate with the current state; requests made while a run is in flight merge into one more run. */
  generate(): Promise<void> {
    if (this.running) { this.pending = true; return this.running; }
    this.running = (async () => {
      do {
        this.pending = false;
        await this.generateOnce();
      } while (this.pending);
    })().finally(() => { this.running = null; });
    return this.running;
  }

  /** Whether a run is in flight or queued. */
  get generating(): boolean { return this.running !== null; }

  /** Why the motion on screen differs from the current state (null when it does not). */
  staleReason(): string | null {
    const label = (id: string, action: number) => {
      const meta = this.catalogue.meta(id);
      return `${meta?.title ?? id}: ${meta?.classes[action]?.label ?? `action ${action}`}`;
    };
    return staleReason(this.shown, shownState(this.state), label);
  }

  /** Resolves when no run is in flight or queued. */
  async idle(): Promise<void> {
    while (this.running) await this.running;
  }

  /** Switch the backend of the loaded model (a manual choice overrides the measured one). */
  async setBackend(choice: BackendChoice): Promise<Backend | null> {
    this.state.backend = choice;
    if (!this.model) return null;
    const got = await this.model.setBackend(choice === 'auto' ? (this.trial?.chosen ?? 'wasm') : choice);
    if (choice === 'auto' && !this.trial) void this.measure();
    return got;
  }

  /**
   * In automatic mode, once per model file: time WebGPU against WASM in the background (after the
   * first motion is on screen) and keep the faster backend whose joints agree; remembered.
   */
  measure(): Promise<BackendTrial | null> {
    const model = this.model;
    if (!model || this.state.backend !== 'auto') return Promise.resolve(this.trial);
    if (model.backend !== 'js' && (!model.measureBackends || this.trial)) return Promise.resolve(this.trial);
    this.measuring ??= (async () => {
      if (model.backend === 'js' && model.leaveJavaScript) {
        await nextFrames();   // let the first motion reach the screen before onnxruntime loads
        const up = await model.leaveJavaScript(this.state.action, this.state.seed).catch((e) => {
          this.events.log?.('runtime', `onnxruntime failed to start: ${errorText(e)}`);
          return null;
        });
        if (this.model !== model) return null;
        if (up) {
          this.events.log?.('runtime', `${up.reason} (JavaScript ${up.jsMs.toFixed(1)} ms${up.wasmMs !== undefined ? `, WASM ${up.wasmMs.toFixed(1)} ms, max |Δ| ${up.maxDiffM?.toExponential(1)} m` : ''})`);
          this.upgrade = up;
          if (up.wasmMs === undefined) this.events.notice?.(`${up.reason}; motion is computed more slowly.`, 'warn');
          // the runtimes disagreed: show what the checked runtime computes
          if (up.maxDiffM !== undefined && !(up.maxDiffM <= BACKEND_AGREEMENT_M)) void this.generate();
        }
      }
      if (!model.measureBackends || this.trial || model.backend === 'js') return this.trial;
      const trial: BackendTrial = await model.measureBackends!(this.state.action, this.state.seed, 1).catch((e) => ({
        adapter: '', kind: 'none' as const, batch: 1, chosen: model.backend, reason: `measurement failed: ${errorText(e)}`,
      }));
      if (this.model !== model) return null;
      this.trial = trial;
      this.memory.set(AppController.memoryKey(model.meta, this.loadedWithFp16), trial);
      this.events.log?.('backend-trial', `${trial.reason}${trial.wasmMs !== undefined ? ` (WASM ${trial.wasmMs.toFixed(1)} ms, WebGPU ${trial.webgpuMs?.toFixed(1)} ms, max |Δ| ${trial.maxDiffM?.toExponential(1)} m)` : ''}`);
      this.events.trial?.(trial);
      return trial;
    })();
    return this.measuring;
  }

  private async generateOnce(): Promise<void> {
    const model = this.model;
    if (!model || this.loadingId) return;
    const ev = this.events;
    const my = ++this.generation;
    const { action, seed, variations } = this.state;
    ev.busy?.(true);
    if (this.state.sequence) {
      try {
        await this.composeOnce(model, my);
      } finally {
        ev.busy?.(false);
      }
      return;
    }
    try {
      const r = await model.generate(action, seed, variations);
      if (my !== this.generation || this.model !== model) return;
      const previous = this.last;
      this.last = r;
      this.shown = { model: model.id, action, seed, variations, sequence: '' };
      ev.log?.('generate', `${model.id} class ${action} seed ${seed} ×${variations}: ${r.runMs.toFixed(1)} ms on ${r.backend}`);
      ev.result?.(r, previous);
      void this.measure();  // once per model, after its first motion is on screen
    } catch (e) {
      ev.log?.('generate-error', errorText(e));
      ev.notice?.(`Generation failed: ${errorText(e)}`, 'error');
    } finally {
      ev.busy?.(false);
    }
  }

  /**
   * Compose the state's sequence: the first step is shown as soon as it is in, each later one
   * as it arrives. A newer request (or another model) drops what is still coming.
   */
  private async composeOnce(model: LoadedModel, my: number): Promise<void> {
    const ev = this.events;
    const state = this.state, shown = shownState(state);
    const t0 = performance.now();
    const text = state.sequence, options = sequenceOptions(state);
    let runMs = 0, runs = 0;
    const seqModel = sequenceModel(model);
    seqModel.run = async (c, s, b) => {
      const r = await model.generate(c, s, b);
      runMs += r.runMs;  // the model's own time per run (runs queue behind each other)
      runs++;
      return r.motion.joints;
    };
    const deliver = (motion: Motion, steps: ChosenStep[], complete: boolean) => {
      if (my !== this.generation || this.model !== model) return;
      const previous = this.last;
      this.last = { motion, ms: performance.now() - t0, runMs, backend: model.backend, sequence: { text, options, steps, complete, runs } };
      this.shown = { ...shown, model: model.id };
      ev.result?.(this.last, previous);
    };
    const abort = new AbortController();
    try {
      const steps = parseSequence(text, model.meta.classes, model.meta.frames, options.blend);
      const r = await composeSequence(seqModel, steps, options, {
        signal: abort.signal,
        onPartial: (p) => {
          if (my !== this.generation || this.model !== model) { abort.abort(); return; }
          deliver(p.motion, p.steps, false);
          // the first step is on screen: the rest runs ~10x faster once onnxruntime has taken over
          if (model.backend === 'js') void this.measure();
        },
      });
      deliver(r.motion, r.steps, true);
      ev.log?.('sequence', `${model.id} ${text}: ${r.motion.frames} frames in ${(performance.now() - t0).toFixed(0)} ms (${runMs.toFixed(0)} ms of model runs)`);
      void this.measure();
    } catch (e) {
      if (abort.signal.aborted) return;
      ev.log?.('sequence-error', errorText(e));
      ev.notice?.(`The sequence could not be made: ${errorText(e)}`, 'error');
    }
  }

  private onBackendChange(e: BackendEvent) {
    this.events.log?.('backend', `${e.from ?? '-'} → ${e.to} (${e.cause}): ${e.reason}`);
    if (e.cause === 'fallback') this.events.notice?.(`Switched to WebAssembly: ${e.reason}.`, 'warn');
    else if (e.cause === 'measured') this.events.notice?.(`Switched to WebGPU: ${e.reason}.`, 'info');
    else if (e.cause === 'initial' && e.to === 'wasm' && this.state.backend === 'webgpu') this.events.notice?.(`${e.reason}.`, 'warn');
    this.events.backend?.(e);
  }
}

/** Resolves after two animation frames in a page (the current result drawn), at once elsewhere. */
function nextFrames(): Promise<void> {
  const raf = globalThis.requestAnimationFrame;
  if (typeof raf !== 'function' || typeof document === 'undefined' || document.hidden) return Promise.resolve();
  return new Promise((r) => raf(() => raf(() => r())));
}
