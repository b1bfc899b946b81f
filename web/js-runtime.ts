/**
 * A session of the JavaScript ONNX runtime that runs in a Web Worker (web/js-runtime.worker.ts),
 * with the same shape as JsSession (inputNames, outputNames, run, release). Where workers are
 * unavailable the runtime runs on the main thread instead. A model the runtime cannot run is
 * reported by the first run (an OnnxJsError), on which ActFormerModel moves to WASM.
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
  // Open the model and return at once: a run asked for meanwhile is posted straight away and the
  // worker starts it as soon as the model is open, so the page can set up WebGL in the meantime.
  const names = { inputs: [] as string[], outputs: ['joints'] };
  const opened: Promise<JsSessionLike | null> = call({ kind: 'create', bytes: bytes.slice() }).then(
    (o) => { names.inputs = o.inputNames as string[]; names.outputs = o.outputNames as string[]; return null; },
    (e) => {
      worker.terminate();
      if (e instanceof OnnxJsError) throw e;            // the model itself: the caller falls back to WASM
      return JsSession.create(bytes);                    // the worker could not start: this thread
    },
  );
  opened.catch(() => undefined);                         // reported by the first run
  return {
    get inputNames() { return names.inputs; },
    get outputNames() { return names.outputs; },
    run: async (feeds: Record<string, Feed>) => {
      const posted = call({ kind: 'run', feeds });
      posted.catch(() => undefined);
      const here = await opened;
      return here ? here.run(feeds) : (await posted).out as Record<string, JsTensor>;
    },
    release: async () => {
      const here = await opened.catch(() => null);
      if (here) return here.release();
      await call({ kind: 'release' }).catch(() => undefined);
      worker.terminate();
    },
  };
}
