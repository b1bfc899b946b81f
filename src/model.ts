/**
 * The model runner: fetches `<id>.json` + `<id>.onnx` (with download progress), verifies the ONNX
 * file's size and sha256 against the metadata, opens a session — onnxruntime-web on WASM or
 * WebGPU, or the small JavaScript interpreter (src/onnx-js.ts) that needs no runtime download —
 * and generates seeded motion, timing each run.
 *
 * Framework-free; onnxruntime is injected (`getOrt`) so the same code runs in the browser (dynamic
 * import, own chunk) and in Node tests (onnxruntime-web's WASM build).
 */
import type * as OrtTypes from 'onnxruntime-web';
import { isUint32, seededNoise, sampleSeed } from './noise';
import { sha256Hex } from './sha256';
import { metaErrors } from './schema';
import { allFinite, skeletonFromMeta, type JointMeta, type Motion, type Skeleton } from './skeleton';
import { JsSession, type JsSessionLike } from './onnx-js';

export type OrtModule = typeof OrtTypes;
/** js: src/onnx-js.ts, the first motion's runtime (no 11 MB WASM to fetch) and the no-WASM fallback. */
export type Backend = 'webgpu' | 'wasm' | 'js';
/** The backends onnxruntime provides. */
export type OrtBackend = Exclude<Backend, 'js'>;
export type BackendChoice = 'auto' | Backend;

export interface OnnxFileMeta { file: string; bytes: number; sha256: string; max_abs_diff_m?: number }

export interface ClassMeta { index: number; name: string; label: string }

/** One statistic of an evaluation: mean and percentile interval (or mean ± ci), per-round values. */
export interface Metric { mean?: number; lo?: number; hi?: number; ci?: number; values?: number[] }

/** The part of `ModelMeta.evaluation` (what `actformer.evaluate` writes, protocol v2) the page reads. */
export interface Evaluation {
  protocol?: { version?: number; class_names?: string[]; [key: string]: unknown };
  generated?: Record<string, Metric | null>;
  real?: Record<string, Metric | null>;
  ratio?: Record<string, Metric | null>;
  reference_names?: Record<string, string>;
  [key: string]: unknown;
}

/**
 * `public/models/<id>.json`: export/actformer/model_meta.schema.json defines it (validateMeta
 * checks it against that file), docs/contract.md explains it. Unknown extra keys are kept.
 */
export interface ModelMeta {
  id: string;
  title: string;
  persons: number;
  frames: number;
  fps: number;
  latent_size: number;
  noise?: unknown;
  classes: ClassMeta[];
  joints: JointMeta[];
  limb_lengths: number[];
  dataset?: { name?: string; licence?: string; license?: string; attribution?: string; url?: string };
  training?: {
    steps?: number; wall_time_s?: number; hardware?: string; ema?: boolean; config?: string;
    networks?: Record<string, string | number | boolean>; selected_by?: string;
  };
  evaluation?: Evaluation;
  /** Low-pass filters inside the graph (Gaussian sigma in frames; 0 = off, the paper's output). */
  postprocess?: { smooth_root_sigma_frames?: number; smooth_limbs_sigma_frames?: number };
  onnx: OnnxFileMeta;
  onnx_fp16?: OnnxFileMeta;
  [key: string]: unknown;
}

export interface Manifest { models: string[] }

export type LoadErrorKind = 'missing' | 'network' | 'truncated' | 'checksum' | 'metadata' | 'session' | 'aborted';

/** A model could not be loaded; `kind` says why, `message` says it for people. */
export class ModelLoadError extends Error {
  constructor(public kind: LoadErrorKind, message: string, public url?: string, options?: { cause?: unknown }) {
    super(message, options);
    this.name = 'ModelLoadError';
  }
}

export interface Progress {
  phase: 'metadata' | 'download' | 'verify' | 'session';
  loaded: number;
  total: number;
  /** 0..1 over the whole load. */
  fraction: number;
}

export interface BackendEvent {
  from: Backend | null;
  to: Backend;
  reason: string;
  /**
   * initial: chosen at load; requested: setBackend(); fallback: WebGPU failed or its device was
   * lost; measured: measureBackends() found WebGPU faster and in agreement with WASM;
   * upgraded: leaveJavaScript() moved the model from the JavaScript runtime to onnxruntime.
   */
  cause: 'initial' | 'requested' | 'fallback' | 'measured' | 'upgraded';
}

export interface LoadOptions {
  /** Folder URL holding `<id>.json` and the ONNX files (e.g. `./models/`). */
  baseUrl: string | URL;
  id: string;
  /** Metadata already fetched (skips fetching `<id>.json`). */
  meta?: ModelMeta;
  backend?: BackendChoice;
  /** Load `onnx_fp16` when the metadata lists one. */
  allowFp16?: boolean;
  fetch?: typeof fetch;
  signal?: AbortSignal;
  onProgress?: (p: Progress) => void;
  /** Returns onnxruntime for a backend (the browser may load a smaller WASM-only build). */
  getOrt: (backend: OrtBackend) => Promise<OrtModule>;
  /**
   * In automatic mode, open the model on the JavaScript runtime (no onnxruntime needed, so the
   * first motion does not wait for its download and compile); leaveJavaScript() moves it on.
   */
  jsFirst?: boolean;
  /** Opens a JavaScript-runtime session (the page runs it in a worker); default: this thread. */
  createJsSession?: (bytes: Uint8Array) => Promise<JsSessionLike>;
  /** Called when the backend is chosen and whenever it changes (e.g. WebGPU lost → WASM). */
  onBackendChange?: (e: BackendEvent) => void;
  /** WASM threads (default 1; more only helps when the page is cross-origin isolated). */
  numThreads?: number;
  /** Things worth telling people that are not errors (e.g. fp16 file unusable, fp32 used). */
  onNotice?: (text: string) => void;
}

type Session = OrtTypes.InferenceSession | JsSessionLike;

/** What leaveJavaScript() measured: both runtimes on the same input, and where the model went. */
export interface RuntimeUpgrade {
  jsMs: number;
  wasmMs?: number;
  /** Largest joint difference between the JavaScript runtime and WASM, metres. */
  maxDiffM?: number;
  chosen: Backend;
  reason: string;
}

export interface GenerateResult {
  motion: Motion;
  /** Wall time of session.run (plus noise and input set-up) in ms. */
  ms: number;
  runMs: number;
  backend: Backend;
}

const isBrowser = typeof window !== 'undefined' && typeof document !== 'undefined';

/** Resolve a file name against a folder URL; relative folders resolve against the page. */
export function resolveUrl(base: string | URL, file: string): string {
  const b = typeof base === 'string' ? base : base.href;
  const root = isBrowser ? document.baseURI : 'http://localhost/';
  const folder = new URL(b.endsWith('/') ? b : `${b}/`, root);
  return new URL(file, folder).href;
}

export async function fetchJson<T>(url: string, f: typeof fetch = fetch, signal?: AbortSignal): Promise<T> {
  let res: Response;
  try {
    res = await f(url, { signal });
  } catch (e) {
    if (signal?.aborted) throw new ModelLoadError('aborted', 'Loading was cancelled.', url, { cause: e });
    throw new ModelLoadError('network', `Could not fetch ${url}: ${errorText(e)}`, url, { cause: e });
  }
  if (!res.ok) throw new ModelLoadError('missing', `${url} answered HTTP ${res.status}.`, url);
  const text = await res.text();
  try {
    return JSON.parse(text) as T;
  } catch (e) {
    throw new ModelLoadError('metadata', `${url} is not valid JSON (${errorText(e)}).`, url, { cause: e });
  }
}

export async function loadManifest(baseUrl: string | URL, f: typeof fetch = fetch): Promise<Manifest> {
  const url = resolveUrl(baseUrl, 'manifest.json');
  const m = await fetchJson<Manifest>(url, f);
  if (!m || !Array.isArray(m.models) || m.models.some((x) => typeof x !== 'string')) {
    throw new ModelLoadError('metadata', `${url} must look like {"models": ["id", ...]}.`, url);
  }
  return { models: [...new Set(m.models)] };
}

export async function loadMeta(baseUrl: string | URL, id: string, f: typeof fetch = fetch, signal?: AbortSignal): Promise<ModelMeta> {
  const url = resolveUrl(baseUrl, `${id}.json`);
  const meta = await fetchJson<ModelMeta>(url, f, signal);
  validateMeta(meta, url);
  return meta;
}

/**
 * Throws ModelLoadError('metadata') when the metadata breaks the contract
 * (export/actformer/model_meta.schema.json, src/schema.ts) or its joints do not form a skeleton.
 */
export function validateMeta(meta: ModelMeta, where = 'metadata'): void {
  const errors = metaErrors(meta);
  if (errors.length) {
    const more = errors.length > 3 ? ` (and ${errors.length - 3} more)` : '';
    throw new ModelLoadError('metadata', `${where}: ${errors.slice(0, 3).join('; ')}${more}`, where);
  }
  try {
    skeletonFromMeta(meta.joints);
  } catch (e) {
    throw new ModelLoadError('metadata', `${where}: ${errorText(e)}`, where);
  }
}

/** Download with progress; checks HTTP status and the byte count. */
export async function fetchBytes(
  url: string,
  expectedBytes: number | undefined,
  opts: { fetch?: typeof fetch; signal?: AbortSignal; onProgress?: (loaded: number, total: number) => void } = {},
): Promise<Uint8Array> {
  const f = opts.fetch ?? fetch;
  let res: Response;
  try {
    res = await f(url, { signal: opts.signal });
  } catch (e) {
    if (opts.signal?.aborted) throw new ModelLoadError('aborted', 'Loading was cancelled.', url, { cause: e });
    throw new ModelLoadError('network', `Could not download ${url}: ${errorText(e)}`, url, { cause: e });
  }
  if (!res.ok) {
    throw new ModelLoadError('missing', `The model file ${fileName(url)} is missing (HTTP ${res.status}).`, url);
  }
  const header = Number(res.headers.get('content-length'));
  // A compressed transfer's content-length is not the file size: trust the metadata first.
  const total = expectedBytes || (Number.isFinite(header) && header > 0 ? header : 0);
  let bytes: Uint8Array;
  try {
    if (!res.body || !opts.onProgress) {
      bytes = new Uint8Array(await res.arrayBuffer());
      opts.onProgress?.(bytes.length, total || bytes.length);
    } else {
      const reader = res.body.getReader();
      const chunks: Uint8Array[] = [];
      let loaded = 0;
      for (;;) {
        const { done, value } = await reader.read();
        if (done) break;
        chunks.push(value);
        loaded += value.length;
        opts.onProgress(loaded, Math.max(total, loaded));
      }
      bytes = concat(chunks, loaded);
    }
  } catch (e) {
    if (opts.signal?.aborted) throw new ModelLoadError('aborted', 'Loading was cancelled.', url, { cause: e });
    throw new ModelLoadError('network', `Download of ${fileName(url)} broke off: ${errorText(e)}`, url, { cause: e });
  }
  if (expectedBytes && bytes.length !== expectedBytes) {
    const what = bytes.length < expectedBytes ? 'truncated' : 'larger than expected';
    throw new ModelLoadError('truncated', `The model file ${fileName(url)} is ${what}: ${bytes.length} of ${expectedBytes} bytes.`, url);
  }
  return bytes;
}

function concat(chunks: Uint8Array[], n: number): Uint8Array {
  if (chunks.length === 1) return chunks[0];
  const out = new Uint8Array(n);
  let o = 0;
  for (const c of chunks) { out.set(c, o); o += c.length; }
  return out;
}

/** WebGPU adapter present? (false in Node and in browsers without WebGPU) */
export async function hasWebGPU(): Promise<boolean> {
  return (await webGpuAdapter()).kind !== 'none';
}

export type AdapterKind = 'none' | 'software' | 'hardware';

/**
 * The WebGPU adapter the browser offers, and whether it is software (a fallback adapter such as
 * SwiftShader or llvmpipe: much slower than WASM for a model this small).
 */
export async function webGpuAdapter(): Promise<{ kind: AdapterKind; description: string }> {
  type Info = { vendor?: string; architecture?: string; device?: string; description?: string; isFallbackAdapter?: boolean };
  type Adapter = { info?: Info; isFallbackAdapter?: boolean; requestAdapterInfo?: () => Promise<Info> };
  const gpu = (globalThis.navigator as Navigator & { gpu?: { requestAdapter(): Promise<Adapter | null> } } | undefined)?.gpu;
  if (!gpu) return { kind: 'none', description: 'no WebGPU in this browser' };
  let adapter: Adapter | null = null;
  try {
    adapter = await gpu.requestAdapter();
  } catch {
    adapter = null;
  }
  if (!adapter) return { kind: 'none', description: 'no WebGPU adapter' };
  const info: Info = adapter.info ?? (await adapter.requestAdapterInfo?.().catch(() => ({}))) ?? {};
  const description = [info.vendor, info.architecture, info.device, info.description].filter(Boolean).join(' ') || 'unnamed adapter';
  const software = !!(adapter.isFallbackAdapter || info.isFallbackAdapter)
    || /swiftshader|llvmpipe|lavapipe|software|basic render/i.test(description);
  return { kind: software ? 'software' : 'hardware', description };
}

/** What measureBackends() found: both timings (median ms per run), their agreement, the choice. */
export interface BackendTrial {
  adapter: string;
  kind: AdapterKind;
  batch: number;
  wasmMs?: number;
  webgpuMs?: number;
  /** Largest joint difference between the two backends on the same input, metres. */
  maxDiffM?: number;
  chosen: Backend;
  reason: string;
}

/** Joints must agree this closely (metres) before the page trusts WebGPU's output. */
export const BACKEND_AGREEMENT_M = 1e-4;

/**
 * A loaded generator. `generate()` runs are serialised; a failing WebGPU or JavaScript-runtime run
 * (error, device lost, non-finite output) switches the model to WASM, reports it via
 * onBackendChange, and is retried.
 */
export class ActFormerModel {
  readonly skeleton: Skeleton;
  /** Which ONNX file was loaded. */
  readonly file: OnnxFileMeta;
  readonly fp16: boolean;
  backend: Backend;
  /** Reason for the current backend (e.g. "no WebGPU adapter"). */
  backendReason: string;
  private queue: Promise<unknown> = Promise.resolve();
  private deviceLost: string | null = null;
  private disposed = false;

  private constructor(
    readonly meta: ModelMeta,
    private bytes: Uint8Array,
    private ort: OrtModule | null,
    private session: Session,
    backend: Backend,
    reason: string,
    file: OnnxFileMeta,
    private opts: LoadOptions,
  ) {
    this.skeleton = skeletonFromMeta(meta.joints);
    this.backend = backend;
    this.backendReason = reason;
    this.file = file;
    this.fp16 = file !== meta.onnx;
  }

  get id(): string { return this.meta.id; }
  get sizeBytes(): number { return this.bytes.length; }

  /** Fetch metadata + ONNX, verify, open a session. Throws ModelLoadError. */
  static async load(opts: LoadOptions): Promise<ActFormerModel> {
    const f = opts.fetch ?? fetch;
    const report = (phase: Progress['phase'], loaded: number, total: number, fraction: number) =>
      opts.onProgress?.({ phase, loaded, total, fraction: Math.min(1, Math.max(0, fraction)) });
    report('metadata', 0, 0, 0);
    const meta = opts.meta ?? await loadMeta(opts.baseUrl, opts.id, f, opts.signal);
    if (opts.meta) validateMeta(meta, `${opts.id}.json`);
    if (opts.allowFp16 && meta.onnx_fp16?.file) {
      try {
        return await ActFormerModel.loadFile(meta, meta.onnx_fp16, opts, report);
      } catch (e) {
        if (e instanceof ModelLoadError && e.kind === 'aborted') throw e;
        // The smaller file is optional: say why, then use the fp32 one.
        opts.onNotice?.(`The fp16 model could not be used (${errorText(e)}); loading the fp32 model instead.`);
      }
    }
    return ActFormerModel.loadFile(meta, meta.onnx, opts, report);
  }

  private static async loadFile(
    meta: ModelMeta, file: OnnxFileMeta, opts: LoadOptions,
    report: (phase: Progress['phase'], loaded: number, total: number, fraction: number) => void,
  ): Promise<ActFormerModel> {
    const f = opts.fetch ?? fetch;
    const url = resolveUrl(opts.baseUrl, file.file);
    const bytes = await fetchBytes(url, file.bytes, {
      fetch: f,
      signal: opts.signal,
      onProgress: (l, t) => report('download', l, t, 0.02 + 0.88 * (t ? l / t : 0)),
    });
    report('verify', bytes.length, bytes.length, 0.92);
    const digest = await sha256Hex(bytes);
    if (digest !== file.sha256.toLowerCase()) {
      throw new ModelLoadError('checksum',
        `The model file ${file.file} is corrupt: its sha256 ${digest.slice(0, 12)}… does not match ${file.sha256.slice(0, 12)}… in ${meta.id}.json.`, url);
    }
    report('session', bytes.length, bytes.length, 0.95);
    const { ort, session, backend, reason } = await openSession(bytes, opts);
    const model = new ActFormerModel(meta, bytes, ort, session, backend, reason, file, opts);
    if (backend === 'webgpu') model.watchDevice();
    opts.onBackendChange?.({ from: null, to: backend, reason, cause: 'initial' });
    report('session', bytes.length, bytes.length, 1);
    return model;
  }

  /**
   * Generate `batch` samples of class `classId` with seeds seed, seed+1, ... (mod 2^32) in one run.
   */
  generate(classId: number, seed: number, batch = 1): Promise<GenerateResult> {
    const run = this.queue.then(() => this.generateNow(classId, seed, batch));
    this.queue = run.catch(() => undefined);
    return run;
  }

  /** Switch backend explicitly (e.g. from a settings menu). */
  async setBackend(choice: BackendChoice): Promise<Backend> {
    const job = this.queue.then(async () => {
      const { ort, session, backend, reason } = await openSession(this.bytes, { ...this.opts, backend: choice });
      const from = this.backend;
      await this.session.release().catch(() => undefined);
      Object.assign(this, { ort, session, backend, backendReason: reason, deviceLost: null });
      if (backend === 'webgpu') this.watchDevice();
      this.opts.onBackendChange?.({ from, to: backend, reason, cause: 'requested' });
      return backend;
    });
    this.queue = job.catch(() => undefined);
    return job;
  }

  /**
   * On the JavaScript runtime (automatic mode): open onnxruntime's WASM session, run both on the
   * same input, and move to WASM — the faster here by ~10× — when its joints agree within
   * BACKEND_AGREEMENT_M; on disagreement WASM (the runtime checked against Python) is used too.
   * If onnxruntime cannot start (no WebAssembly, blocked download), the model stays on JavaScript.
   */
  leaveJavaScript(classId = 0, seed = 1): Promise<RuntimeUpgrade | null> {
    const job = this.queue.then(() => this.leaveJavaScriptNow(classId, seed));
    this.queue = job.catch(() => undefined);
    return job;
  }

  private async leaveJavaScriptNow(classId: number, seed: number): Promise<RuntimeUpgrade | null> {
    if (this.backend !== 'js' || this.disposed) return null;
    const noise = seededNoise(seed, 1, this.meta.latent_size, this.meta.frames);
    const js = await runOnce(null, this.session, this.meta, classId, noise, 1);
    let ort: OrtModule, session: OrtTypes.InferenceSession;
    try {
      ({ ort, session } = await openOrtSession(this.bytes, this.opts, 'wasm'));
    } catch (e) {
      const reason = `onnxruntime could not start (${errorText(e)}): staying on the JavaScript runtime`;
      this.backendReason = reason;
      return { jsMs: js.runMs, chosen: 'js', reason };
    }
    if (this.disposed) { await session.release().catch(() => undefined); return null; }
    const runs: number[] = [];
    let wasm = js;
    for (let i = 0; i < 3; i++) {   // the first run warms up and is not counted
      wasm = await runOnce(ort, session, this.meta, classId, noise, 1);
      if (i > 0) runs.push(wasm.runMs);
    }
    const wasmMs = Math.min(...runs);
    const maxDiffM = disagreementM(wasm.joints, js.joints);
    const agree = maxDiffM <= BACKEND_AGREEMENT_M;
    if (agree && js.runMs < wasmMs) {
      await session.release().catch(() => undefined);
      const reason = `the JavaScript runtime measured faster than WASM (${js.runMs.toFixed(1)} vs ${wasmMs.toFixed(1)} ms)`;
      this.backendReason = reason;
      return { jsMs: js.runMs, wasmMs, maxDiffM, chosen: 'js', reason };
    }
    const reason = agree
      ? `WASM: faster than the JavaScript runtime that drew the first motion (${wasmMs.toFixed(1)} vs ${js.runMs.toFixed(1)} ms), same joints`
      : `WASM: the JavaScript runtime disagreed with it by ${maxDiffM.toExponential(1)} m`;
    const from = this.backend;
    await this.session.release().catch(() => undefined);
    Object.assign(this, { ort, session, backend: 'wasm' as Backend, backendReason: reason, deviceLost: null });
    this.opts.onBackendChange?.({ from, to: 'wasm', reason, cause: 'upgraded' });
    return { jsMs: js.runMs, wasmMs, maxDiffM, chosen: 'wasm', reason };
  }

  /**
   * Time WebGPU against WASM on the same input and switch to WebGPU only when it is faster and its
   * joints agree with WASM's within BACKEND_AGREEMENT_M. Skips software adapters. Runs in the
   * generate queue, so it never overlaps a run; the model stays usable on WASM throughout.
   */
  measureBackends(classId = 0, seed = 1, batch = 1, runs = 3): Promise<BackendTrial> {
    const job = this.queue.then(() => this.measureNow(classId, seed, batch, runs));
    this.queue = job.catch(() => undefined);
    return job;
  }

  private async measureNow(classId: number, seed: number, batch: number, runs: number): Promise<BackendTrial> {
    const adapter = await webGpuAdapter();
    const base = { adapter: adapter.description, kind: adapter.kind, batch };
    if (this.backend === 'js') return { ...base, chosen: 'js', reason: 'on the JavaScript runtime (onnxruntime not loaded)' };
    if (this.backend !== 'wasm') return { ...base, chosen: this.backend, reason: 'already on WebGPU' };
    if (adapter.kind !== 'hardware') {
      const reason = adapter.kind === 'none' ? adapter.description : `software WebGPU adapter (${adapter.description}) skipped`;
      return { ...base, chosen: 'wasm', reason };
    }
    let gpuOrt: OrtModule, gpuSession: OrtTypes.InferenceSession;
    try {
      ({ ort: gpuOrt, session: gpuSession } = await openOrtSession(this.bytes, this.opts, 'webgpu'));
    } catch (e) {
      return { ...base, chosen: 'wasm', reason: `WebGPU session failed (${errorText(e)})` };
    }
    const noise = seededNoise(seed, batch, this.meta.latent_size, this.meta.frames);
    const time = async (ort: OrtModule | null, session: Session) => {
      const ms: number[] = [];
      let joints: Float32Array = new Float32Array(0);
      for (let i = 0; i <= runs; i++) {   // the first run warms up and is not counted
        const r = await runOnce(ort, session, this.meta, classId, noise, batch);
        if (i > 0) ms.push(r.runMs);
        joints = r.joints;
      }
      ms.sort((a, b) => a - b);
      return { ms: ms[ms.length >> 1], joints };
    };
    try {
      const wasm = await time(this.ort, this.session);
      const gpu = await time(gpuOrt, gpuSession);
      const maxDiffM = disagreementM(wasm.joints, gpu.joints);
      const trial = { ...base, wasmMs: wasm.ms, webgpuMs: gpu.ms, maxDiffM };
      const agree = maxDiffM <= BACKEND_AGREEMENT_M;
      if (gpu.ms < wasm.ms && agree) {
        const from = this.backend;
        const reason = `WebGPU measured faster (${gpu.ms.toFixed(1)} vs ${wasm.ms.toFixed(1)} ms) and agrees with WASM`;
        await this.session.release().catch(() => undefined);
        Object.assign(this, { ort: gpuOrt, session: gpuSession, backend: 'webgpu' as Backend, backendReason: reason, deviceLost: null });
        this.watchDevice();
        this.opts.onBackendChange?.({ from, to: 'webgpu', reason, cause: 'measured' });
        return { ...trial, chosen: 'webgpu', reason };
      }
      await gpuSession.release().catch(() => undefined);
      const reason = !agree
        ? `WebGPU disagrees with WASM by ${maxDiffM.toExponential(1)} m: staying on WASM`
        : `WASM measured faster (${wasm.ms.toFixed(1)} vs ${gpu.ms.toFixed(1)} ms): staying on WASM`;
      this.backendReason = reason;
      return { ...trial, chosen: 'wasm', reason };
    } catch (e) {
      await gpuSession.release().catch(() => undefined);
      return { ...base, chosen: 'wasm', reason: `WebGPU run failed (${errorText(e)})` };
    }
  }

  /** The GPUDevice onnxruntime uses, when on WebGPU (e.g. to watch or, in tests, destroy it). */
  async webgpuDevice(): Promise<{ destroy(): void; lost: Promise<unknown> } | null> {
    if (this.backend !== 'webgpu' || !this.ort) return null;
    try {
      return ((await this.ort.env.webgpu.device) as unknown as { destroy(): void; lost: Promise<unknown> }) ?? null;
    } catch {
      return null;
    }
  }

  async dispose(): Promise<void> {
    if (this.disposed) return;
    this.disposed = true;
    await this.queue.catch(() => undefined);
    await this.session.release().catch(() => undefined);
  }

  private async generateNow(classId: number, seed: number, batch: number): Promise<GenerateResult> {
    if (this.disposed) throw new Error('model was disposed');
    const { classes, latent_size: Z, frames: T, persons: P } = this.meta;
    if (!Number.isInteger(classId) || classId < 0 || classId >= classes.length) {
      throw new RangeError(`action class ${classId} is outside 0..${classes.length - 1}`);
    }
    if (!isUint32(seed)) throw new RangeError(`seed ${seed} is not a uint32`);
    if (!Number.isInteger(batch) || batch < 1 || batch > 64) throw new RangeError(`batch ${batch} must be 1..64`);
    if (this.backend === 'webgpu' && this.deviceLost) {
      await this.fallBackToWasm(`the WebGPU device was lost (${this.deviceLost})`);
    }
    const t0 = now();
    const noise = seededNoise(seed, batch, Z, T);
    let out: { joints: Float32Array; runMs: number };
    try {
      out = await this.runSession(classId, noise, batch);
    } catch (e) {
      if (this.backend === 'wasm') throw e;
      const what = this.backend === 'webgpu' ? 'WebGPU failed' : 'the JavaScript runtime cannot run this model';
      await this.fallBackToWasm(`${what}: ${errorText(e)}`);
      out = await this.runSession(classId, noise, batch);
    }
    const J = this.meta.joints.length;
    const motion: Motion = {
      joints: out.joints, batch, persons: P, frames: T, numJoints: J, fps: this.meta.fps, classId,
      seeds: Array.from({ length: batch }, (_, b) => sampleSeed(seed, b)),
    };
    return { motion, ms: now() - t0, runMs: out.runMs, backend: this.backend };
  }

  private async runSession(classId: number, noise: Float32Array, batch: number): Promise<{ joints: Float32Array; runMs: number }> {
    const out = await runOnce(this.ort, this.session, this.meta, classId, noise, batch);
    if (this.backend !== 'wasm' && !allFinite(out.joints)) throw new Error(`non-finite joints from ${this.backend === 'js' ? 'the JavaScript runtime' : 'WebGPU'}`);
    return out;
  }

  private async fallBackToWasm(reason: string): Promise<void> {
    const from = this.backend;
    const { ort, session } = await openSession(this.bytes, { ...this.opts, backend: 'wasm' });
    await this.session.release().catch(() => undefined);
    Object.assign(this, { ort, session, backend: 'wasm' as Backend, backendReason: reason, deviceLost: null });
    this.opts.onBackendChange?.({ from, to: 'wasm', reason, cause: 'fallback' });
  }

  private watchDevice(): void {
    const session = this.session;
    void (async () => {
      try {
        const device = (await this.ort?.env.webgpu.device) as unknown as { lost?: Promise<{ message?: string; reason?: string }> } | undefined;
        const info = await device?.lost;
        if (info && this.session === session && this.backend === 'webgpu' && !this.disposed) {
          this.deviceLost = info.message || info.reason || 'unknown reason';
          // Switch now (queued behind any run in flight) so the page can say so at once.
          const job = this.queue.then(async () => {
            if (this.backend === 'webgpu' && this.deviceLost && !this.disposed) {
              await this.fallBackToWasm(`the WebGPU device was lost (${this.deviceLost})`);
            }
          });
          this.queue = job.catch(() => undefined);
        }
      } catch {
        /* no device to watch */
      }
    })();
  }
}

/**
 * One session run: feeds from class and noise, shape-checked joints copied out of the runtime's
 * buffers. `ort` is null for the JavaScript runtime (plain objects are its tensors).
 */
async function runOnce(
  ort: OrtModule | null, session: Session, meta: ModelMeta, classId: number, noise: Float32Array, batch: number,
): Promise<{ joints: Float32Array; runMs: number }> {
  const { latent_size: Z, frames: T, persons: P } = meta;
  const J = meta.joints.length;
  const ids = BigInt64Array.from({ length: batch }, () => BigInt(classId));
  const t0 = now();
  const results: Record<string, { dims: readonly number[]; data: unknown; location?: string; getData?: (release?: boolean) => Promise<unknown>; dispose?: () => void }> = ort
    ? await (session as OrtTypes.InferenceSession).run({
      class_id: new ort.Tensor('int64', ids, [batch]),
      noise: new ort.Tensor('float32', noise, [batch, Z, T]),
    })
    : await (session as JsSessionLike).run({
      class_id: { type: 'int64', data: ids, dims: [batch] },
      noise: { type: 'float32', data: noise, dims: [batch, Z, T] },
    });
  const runMs = now() - t0;
  const out = results.joints ?? results[session.outputNames[0]];
  const want = [batch, P, T, J, 3];
  if (out?.dims.length !== 5 || out.dims.some((d, i) => Number(d) !== want[i])) {
    throw new Error(`model output "joints" has shape [${out?.dims.join(', ')}], expected [${want.join(', ')}]`);
  }
  // Copy out of ORT's buffers (WebGPU tensors must be downloaded; WASM views may be reused).
  const data = out.location === 'gpu-buffer' && out.getData ? await out.getData(true) : out.data;
  const joints = Float32Array.from(data as Float32Array);
  for (const t of Object.values(results)) t.dispose?.();
  return { joints, runMs };
}

async function openSession(bytes: Uint8Array, opts: LoadOptions): Promise<{ ort: OrtModule | null; session: Session; backend: Backend; reason: string }> {
  const choice = opts.backend ?? 'auto';
  let reason = '';
  if (choice === 'js' || (choice === 'auto' && opts.jsFirst)) {
    try {
      const session = await (opts.createJsSession ?? JsSession.create)(bytes);
      return {
        ort: null, session, backend: 'js',
        reason: choice === 'js' ? 'JavaScript runtime requested' : 'first motion on the JavaScript runtime while onnxruntime loads',
      };
    } catch (e) {
      reason = `the JavaScript runtime cannot run this model (${errorText(e)}), using WASM`;
    }
  } else if (choice === 'auto') {
    // WASM first: fast to start and predictable; WebGPU is timed afterwards (measureBackends)
    reason = 'WASM first; WebGPU is measured in the background';
  } else if (choice === 'webgpu') {
    if (await hasWebGPU()) {
      try {
        return { ...(await openOrtSession(bytes, opts, 'webgpu')), backend: 'webgpu', reason: 'WebGPU requested' };
      } catch (e) {
        reason = `WebGPU session failed (${errorText(e)}), using WASM`;
      }
    } else {
      reason = 'WebGPU requested but no adapter is available, using WASM';
    }
  } else {
    reason = 'WASM requested';
  }
  try {
    return { ...(await openOrtSession(bytes, opts, 'wasm')), backend: 'wasm', reason };
  } catch (e) {
    throw new ModelLoadError('session', `onnxruntime could not open the model: ${errorText(e)}`, undefined, { cause: e });
  }
}

/** onnxruntime for `backend`, configured, with a session on the model bytes. */
async function openOrtSession(bytes: Uint8Array, opts: LoadOptions, backend: OrtBackend): Promise<{ ort: OrtModule; session: OrtTypes.InferenceSession }> {
  const ort = await opts.getOrt(backend);
  configureOrt(ort, opts);
  return { ort, session: await ort.InferenceSession.create(bytes, sessionOptions(backend)) };
}

/**
 * Largest joint difference (metres) of a candidate runtime's output from the reference's;
 * infinite when the candidate's output is not finite.
 */
function disagreementM(reference: Float32Array, candidate: Float32Array): number {
  if (!allFinite(candidate)) return Number.POSITIVE_INFINITY;
  let m = 0;
  for (let i = 0; i < reference.length; i++) m = Math.max(m, Math.abs(reference[i] - candidate[i]));
  return m;
}

/**
 * Session options for a backend. logSeverityLevel 3 (errors only): the session's own logger prints
 * warnings such as "Some nodes were not assigned to the preferred execution providers" (on WebGPU,
 * shape ops run on the CPU by design) through console.error, which env.logLevel does not silence.
 */
export function sessionOptions(backend: OrtBackend): OrtTypes.InferenceSession.SessionOptions {
  return { executionProviders: [backend], graphOptimizationLevel: 'all', logSeverityLevel: 3 };
}

/** The one place onnxruntime's environment is set: warnings off the console, WASM threads. */
export function configureOrt(ort: OrtModule, opts: Pick<LoadOptions, 'numThreads'>): void {
  ort.env.logLevel = 'error';
  ort.env.wasm.numThreads = opts.numThreads ?? 1;
}

function now(): number {
  return globalThis.performance?.now() ?? Date.now();
}

function fileName(url: string): string {
  try {
    return decodeURIComponent(new URL(url).pathname.split('/').pop() || url);
  } catch {
    return url;
  }
}

export function errorText(e: unknown): string {
  if (e instanceof Error) return e.message;
  return String(e);
}

/** Human-readable byte size. */
export function formatBytes(n: number): string {
  if (n < 1024) return `${n} B`;
  if (n < 1024 * 1024) return `${(n / 1024).toFixed(1)} KB`;
  return `${(n / 1024 / 1024).toFixed(n < 10 * 1024 * 1024 ? 2 : 1)} MB`;
}
