/**
 * The JavaScript ONNX runtime (src/onnx-js.ts) in a Web Worker, so that the first motion is
 * computed while the main thread sets up WebGL. Messages: {id, kind: 'create', bytes} and
 * {id, kind: 'run', feeds}; answers {id, ok, ...} with output buffers transferred.
 */
import { JsSession, type Feed } from '../src/onnx-js';

let session: JsSession | null = null;

type Request = { id: number; kind: 'create'; bytes: Uint8Array } | { id: number; kind: 'run'; feeds: Record<string, Feed> } | { id: number; kind: 'release' };

// one request at a time, in order (a run may arrive while the model is still being opened)
let queue: Promise<void> = Promise.resolve();
self.onmessage = (e: MessageEvent<Request>) => {
  queue = queue.then(() => handle(e.data));
};

async function handle(req: Request): Promise<void> {
  try {
    if (req.kind === 'create') {
      session = await JsSession.create(req.bytes);
      self.postMessage({ id: req.id, ok: true, inputNames: session.inputNames, outputNames: session.outputNames });
    } else if (req.kind === 'run') {
      if (!session) throw new Error('no model is open in the worker');
      const out = await session.run(req.feeds);
      // copies, so that no buffer the session still holds (a constant, say) is transferred away
      for (const t of Object.values(out)) t.data = t.data.slice();
      self.postMessage({ id: req.id, ok: true, out }, { transfer: Object.values(out).map((t) => t.data.buffer as ArrayBuffer) });
    } else {
      await session?.release();
      session = null;
      self.postMessage({ id: req.id, ok: true });
    }
  } catch (err) {
    self.postMessage({ id: req.id, ok: false, error: err instanceof Error ? err.message : String(err), name: err instanceof Error ? err.name : 'Error' });
  }
}
