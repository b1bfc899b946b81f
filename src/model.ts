/**
 * The model runner: fetches `<id>.json` + `<id>.onnx` (with download progress), verifies the ONNX
 * file's size and sha256 against the metadata, opens an onnxruntime-web session on WebGPU when an
 * adapter exists (falling back to WASM), and generates seeded motion, timing each run.
 *
 * Framework-free; onnxruntime is injected (`getOrt`) so the same code runs in the browser (dynamic
 * import, own chunk) and in Node tests (onnxruntime-web's WASM build).
 */
import type * as OrtTypes from 'onnxruntime-web';
import { isUint32, seededNoise, sampleSeed } from './noise';
import { sha256Hex } from './sha256';
import { metaErrors } from './schema';
import { allFinite, skeletonFromMeta, type JointMeta, type Motion, type Skeleton } from './skeleton';

export type OrtModule = typeof OrtTypes;
export type Backend = 'webgpu' | 'wasm';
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
  /** initial: chosen at load; requested: setBackend(); fallback: WebGPU failed or its device was lost. */
  cause: 'initial' | 'requested' | 'fallback';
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
  getOrt: (backend: Backend) => Promise<OrtModule>;
  /** Called when the backend is chosen and whenever it changes (e.g. WebGPU lost → WASM). */
  onBackendChange?: (e: BackendEvent) => void;
  /** WASM threads (default 1; more only helps when the page is cross-origin isolated). */
  numThreads?: number;
  /** Things worth telling people that are not errors (e.g. fp16 file unusable, fp32 used). */
  onNotice?: (text: string) => void;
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
  const gpu = (globalThis.navigator as Navigator & { gpu?: { requestAdapter(): Promise<unknown> } } | undefined)?.gpu;
  if (!gpu) return false;
  try {
    return (await gpu.requestAdapter()) != null;
  } catch {
    return false;
  }
}

/**
 * A loaded generator. `generate()` runs are serialised; a failing WebGPU run (error, device lost,
 * non-finite output) switches the model to WASM, reports it via onBackendChange, and is retried.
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
    private ort: OrtModule,
    private session: OrtTypes.InferenceSession,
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

  /** The GPUDevice onnxruntime uses, when on WebGPU (e.g. to watch or, in tests, destroy it). */
  async webgpuDevice(): Promise<{ destroy(): void; lost: Promise<unknown> } | null> {
    if (this.backend !== 'webgpu') return null;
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
      if (this.backend !== 'webgpu') throw e;
      await this.fallBackToWasm(`WebGPU failed: ${errorText(e)}`);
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
    const { Tensor } = this.ort;
    const { latent_size: Z, frames: T, persons: P } = this.meta;
    const J = this.meta.joints.length;
    const feeds = {
      class_id: new Tensor('int64', BigInt64Array.from({ length: batch }, () => BigInt(classId)), [batch]),
      noise: new Tensor('float32', noise, [batch, Z, T]),
    };
    const t0 = now();
    const results = await this.session.run(feeds);
    const runMs = now() - t0;
    const out = results.joints ?? results[this.session.outputNames[0]];
    const want = [batch, P, T, J, 3];
    if (out?.dims.length !== 5 || out.dims.some((d, i) => Number(d) !== want[i])) {
      throw new Error(`model output "joints" has shape [${out?.dims.join(', ')}], expected [${want.join(', ')}]`);
    }
    // Copy out of ORT's buffers (WebGPU tensors must be downloaded; WASM views may be reused).
    const data = out.location === 'gpu-buffer' ? await out.getData(true) : out.data;
    const joints = Float32Array.from(data as Float32Array);
    for (const t of Object.values(results)) t.dispose?.();
    if (this.backend === 'webgpu' && !allFinite(joints)) throw new Error('non-finite joints from WebGPU');
    return { joints, runMs };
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
        const device = (await this.ort.env.webgpu.device) as unknown as { lost?: Promise<{ message?: string; reason?: string }> } | undefined;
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

async function openSession(bytes: Uint8Array, opts: LoadOptions): Promise<{ ort: OrtModule; session: OrtTypes.InferenceSession; backend: Backend; reason: string }> {
  const choice = opts.backend ?? 'auto';
  let reason = '';
  if (choice !== 'wasm') {
    if (await hasWebGPU()) {
      try {
        const ort = await opts.getOrt('webgpu');
        configureOrt(ort, opts);
        const session = await ort.InferenceSession.create(bytes, {
          executionProviders: ['webgpu'],
          graphOptimizationLevel: 'all',
        });
        return { ort, session, backend: 'webgpu', reason: choice === 'webgpu' ? 'WebGPU requested' : 'WebGPU adapter found' };
      } catch (e) {
        reason = `WebGPU session failed (${errorText(e)}), using WASM`;
      }
    } else {
      reason = choice === 'webgpu' ? 'WebGPU requested but no adapter is available, using WASM' : 'no WebGPU adapter, using WASM';
    }
  } else {
    reason = 'WASM requested';
  }
  try {
    const ort = await opts.getOrt('wasm');
    configureOrt(ort, opts);
    const session = await ort.InferenceSession.create(bytes, {
      executionProviders: ['wasm'],
      graphOptimizationLevel: 'all',
    });
    return { ort, session, backend: 'wasm', reason };
  } catch (e) {
    throw new ModelLoadError('session', `onnxruntime could not open the model: ${errorText(e)}`, undefined, { cause: e });
  }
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
