/**
 * A session of the JavaScript ONNX runtime that runs in a Web Worker (web/js-runtime.worker.ts),
 * with the same shape as JsSession (inputNames, outputNames, run, release). Where workers are
 * unavailable the runtime runs on the main thread instead.
 */
import { JsSession, OnnxJsError, type Feed, type JsSessionLike, type JsTensor } from '../src/onnx-js';

let spare: Worker | null = null;

function newWorker(): Worker {
  return new Worker(new URL('./js-runtime.worker.ts', import.meta.url), { type: 'module', name: 'actformer-js-runtime' });
}

/**
 * Start a worker now, so that its script is fetched and compiled while the page loads the model
 * (the first createJsSession takes it). Started later, its start-up waited behind the WebGL set-up.
 */
export function prestartJsWorker(): void {
  try {
    spare ??= newWorker();
  } catch {
    spare = null;
  }
}

export async function createJsSession(bytes: Uint8Array): Promise<JsSessionLike> {
  let worker: Worker;
  try {
    worker = spare ?? newWorker();
    spare = null;
  } catch {
    return JsSession.create(bytes);
  }
  const pending = new Map<number, { resolve: (v: Record<string, unknown>) => void; reject: (e: Error) => void }>();
  let next = 0;
  const fail = (e: Error) => { for (const p of pending.values()) p.reject(e); pending.clear(); };
  worker.onmessage = (e: MessageEvent<{ id: number; ok: boolean; error?: string; name?: string }>) => {
    const p = pending.get(e.data.id);
    if (!p) return;
    pending.delete(e.data.id);
    if (e.data.ok) p.resolve(e.data as Record<string, unknown>);
    else p.reject(e.data.name === 'OnnxJsError' ? new OnnxJsError(e.data.error ?? '') : new Error(e.data.error));
  };
  worker.onerror = (e) => { e.preventDefault(); fail(new Error(`the JavaScript runtime's worker failed: ${e.message || 'it could not start'}`)); };
  const call = (msg: Record<string, unknown>) => new Promise<Record<string, unknown>>((resolve, reject) => {
    const id = ++next;
    pending.set(id, { resolve, reject });
    worker.postMessage({ ...msg, id });
  });
  let opened: Record<string, unknown>;
  try {
    opened = await call({ kind: 'create', bytes: bytes.slice() });
  } catch (e) {
    worker.terminate();
    // a worker that cannot start (blocked by policy, no module workers): run on this thread
    if (e instanceof OnnxJsError) throw e;
    return JsSession.create(bytes);
  }
  return {
    inputNames: opened.inputNames as string[],
    outputNames: opened.outputNames as string[],
    run: async (feeds: Record<string, Feed>) => (await call({ kind: 'run', feeds })).out as Record<string, JsTensor>,
    release: async () => { await call({ kind: 'release' }).catch(() => undefined); worker.terminate(); },
  };
}
