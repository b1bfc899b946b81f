/**
 * Loads onnxruntime-web on demand, in its own chunks:
 *  - the WebGPU (JSEP) build when a WebGPU adapter exists — it also runs the WASM EP;
 *  - the smaller WASM-only build otherwise.
 * The .wasm binaries are bundled by vite (nothing from a CDN) and `env.wasm.wasmPaths` points
 * ORT at those bundled files. `warmUp()` opens a tiny session at page start so the .wasm
 * download + compile run in parallel with the model download.
 */
import { configureOrt, hasWebGPU, sessionOptions, type OrtBackend, type OrtModule } from '../src/model';
import jsepWasmUrl from 'onnxruntime-web/ort-wasm-simd-threaded.jsep.wasm?url';
import wasmOnlyUrl from 'onnxruntime-web/ort-wasm-simd-threaded.wasm?url';

type Build = 'webgpu' | 'wasm';
const builds: Partial<Record<Build, Promise<OrtModule>>> = {};

const abs = (u: string) => new URL(u, document.baseURI).href;

/** An 85-byte ONNX model (float[1] → Identity → float[1]) used to initialise the runtime early. */
const WARMUP_MODEL = 'CAgSDWFjdGZvcm1lci13ZWI6PAoQCgF4EgF5IghJZGVudGl0eRIGd2FybXVwWg8KAXgSCgoICAESBAoCCAFiDwoBeRIKCggIARIECgIIAUIECgAQEQ==';

export function numThreads(): number {
  // Threads need SharedArrayBuffer (cross-origin isolation); static hosting usually lacks it.
  return globalThis.crossOriginIsolated ? Math.min(4, navigator.hardwareConcurrency || 1) : 1;
}

function load(build: Build): Promise<OrtModule> {
  builds[build] ??= (async () => {
    const mod = (build === 'webgpu' ? await import('onnxruntime-web') : await import('onnxruntime-web/wasm')) as unknown as OrtModule;
    mod.env.wasm.wasmPaths = { wasm: abs(build === 'webgpu' ? jsepWasmUrl : wasmOnlyUrl) };
    configureOrt(mod, { numThreads: numThreads() });
    ready.add(build);
    return mod;
  })();
  return builds[build]!;
}

const ready = new Set<Build>();

/** Has a runtime build finished loading? (Then a new model opens on it directly, no JS first.) */
export function ortReady(): boolean {
  return ready.size > 0;
}

export function getOrt(backend: OrtBackend): Promise<OrtModule> {
  // Once the WebGPU build is loaded, reuse it for WASM too (one runtime in memory).
  if (backend === 'wasm' && builds.webgpu && !builds.wasm) return builds.webgpu;
  return load(backend === 'webgpu' ? 'webgpu' : 'wasm');
}

/**
 * Load the runtime for a backend and initialise it (fetch + compile the .wasm) with a tiny model.
 * `started` resolves once the .wasm request is out (its streaming compile runs off the main
 * thread from then on), `done` once the runtime is ready.
 */
export function warmUp(backend: OrtBackend): { started: Promise<void>; done: Promise<void> } {
  let markStarted: () => void = () => undefined;
  const started = new Promise<void>((r) => (markStarted = r));
  const done = (async () => {
    try {
      const ort = await getOrt(backend);
      const bytes = Uint8Array.from(atob(WARMUP_MODEL), (c) => c.charCodeAt(0));
      const creating = ort.InferenceSession.create(bytes, sessionOptions(backend));
      setTimeout(markStarted, 0); // create() has issued the .wasm fetch synchronously or in a microtask
      const s = await creating;
      await s.release();
    } finally {
      markStarted();
    }
  })();
  return { started, done };
}

let adapterProbe: Promise<boolean> | null = null;
/** Does this browser give a WebGPU adapter? (src/model.ts hasWebGPU, asked once) */
export function probeWebGPU(): Promise<boolean> {
  adapterProbe ??= hasWebGPU();
  return adapterProbe;
}
