/**
 * The test and automation hook of the page (web/main.ts installs it as window.__actformer only
 * when window.__actformerTestHook is set before the page's scripts run). Its type is shared with
 * the browser tests (tests/e2e) and the bench, so both sides of it are checked by tsc.
 */
import type { Backend, BackendChoice } from './model';
import type { MotionRenderer } from './renderer';
import type { AppState } from './state';

declare global {
  interface Window { __actformer?: ActformerHook; __actformerTestHook?: boolean }
}

export interface ActformerHook {
  ready: Promise<void>;
  isReady: boolean;
  state: () => AppState & { backendInUse: Backend | null; loading: string | null; error: string | null };
  last: () => null | {
    modelId: string; classId: number; seeds: number[]; dims: number[]; backend: Backend; runMs: number; joints: number[];
    /** Set for a composed sequence: its text, whether all steps are in, and the steps as chosen. */
    sequence?: { text: string; complete: boolean; steps: { action: number; seed: number; frames: number; start: number; pinned: boolean }[] };
  };
  generate: (opts?: Partial<Pick<AppState, 'action' | 'seed' | 'variations'>>) => Promise<void>;
  setBackend: (b: BackendChoice) => Promise<Backend | null>;
  /** Time a number of runs at a batch size on the current backend (for `npm run bench`). */
  bench: (batch: number, runs: number) => Promise<{ backend: Backend; msPerRun: number[] }>;
  /** Compose a sequence in the page: ms from the request to its first part and to the whole on screen. */
  timeSequence: (text: string) => Promise<{ firstMs: number; wholeMs: number; frames: number; parts: number }>;
  firstMotionMs: () => number | null;
  /** Destroy the WebGPU device (tests the fall-back to WASM). */
  loseWebGpuDevice: () => Promise<boolean>;
  /** A timeline of what the page did (newest last, at most 200). */
  events: { t: number; kind: string; text: string }[];
  frame: () => number;
  /** The three.js view (for debugging from the console). */
  renderer: () => MotionRenderer | null;
}

