/**
 * Loads onnxruntime-web on demand, in its own chunks:
 *  - WebGPU (JSEP) build when a WebGPU adapter is used — it also runs the WASM EP;
 *  - the smaller WASM-only build otherwise.
 * The .wasm binaries are bundled by vite (no CDN); their URLs are handed to ORT explicitly.
 */
import type { Backend, OrtModule } from '../src/model';
import jsepWasmUrl from 'onnxruntime-web/ort-wasm-simd-threaded.jsep.wasm?url';
import wasmOnlyUrl from 'onnxruntime-web/ort-wasm-simd-threaded.wasm?url';

let webgpuBuild: Promise<OrtModule> | null = null;
let wasmBuild: Promise<OrtModule> | null = null;

const abs = (u: string) => new URL(u, document.baseURI).href;

function configure(ort: OrtModule, wasmUrl: string): OrtModule {
  ort.env.wasm.wasmPaths = { wasm: abs(wasmUrl) };
  // Threads need SharedArrayBuffer (cross-origin isolation); static hosting usually lacks it.
  ort.env.wasm.numThreads = globalThis.crossOriginIsolated ? Math.min(4, navigator.hardwareConcurrency || 1) : 1;
  ort.env.logLevel = 'error';
  return ort;
}

export function loadWebGpuOrt(): Promise<OrtModule> {
  webgpuBuild ??= import('onnxruntime-web').then((m) => configure(m as unknown as OrtModule, jsepWasmUrl));
  return webgpuBuild;
}

export function loadWasmOrt(): Promise<OrtModule> {
  // Once the WebGPU build is loaded, reuse it for WASM too (one runtime in memory).
  if (webgpuBuild) return webgpuBuild;
  wasmBuild ??= import('onnxruntime-web/wasm').then((m) => configure(m as unknown as OrtModule, wasmOnlyUrl));
  return wasmBuild;
}

export function getOrt(backend: Backend): Promise<OrtModule> {
  return backend === 'webgpu' ? loadWebGpuOrt() : loadWasmOrt();
}

export function numThreads(): number {
  return globalThis.crossOriginIsolated ? Math.min(4, navigator.hardwareConcurrency || 1) : 1;
}
