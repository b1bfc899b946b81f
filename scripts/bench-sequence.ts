#!/usr/bin/env -S node --import tsx
/**
 * `npm run bench:sequence` — how fast a long sequence is ready (a script, not a test), on
 * onnxruntime-web WASM in Node, one thread: a 15-step sequence (the shipped model's actions in
 * turn, unpinned seeds, K candidates each) — time from the request to the first playable part
 * (the first step) and to the whole sequence, and the blending and cleanup alone (the same
 * clips served from memory, so no model runs); then the same in the built page in headless
 * Chromium (WASM), from the request to the first step and to the whole sequence on screen.
 * Options: --model ID, --candidates K, --steps N, --repeats R (median over R, default 3),
 * --no-browser.
 */
import { readFileSync } from 'node:fs';
import { resolve, dirname } from 'node:path';
import { fileURLToPath } from 'node:url';
import { ActFormerModel } from '../src/model';
import { execFileSync } from 'node:child_process';
import {
  composeSequence, DEFAULT_SEQUENCE_OPTIONS, formatSequence, sequenceLength, sequenceModel, type SequenceModel, type SequenceStep,
} from '../src/sequence';
import { launchBrowser, newAppContext, startPreview } from '../tests/e2e/lib';
import { diskFetch, loadOrtWeb } from '../tests/web/helpers';

const ROOT = resolve(dirname(fileURLToPath(import.meta.url)), '..');
const args = process.argv.slice(2);
const opt = (name: string, dflt: string) => {
  const i = args.indexOf(`--${name}`);
  return i >= 0 && args[i + 1] ? args[i + 1] : dflt;
};
const manifest = JSON.parse(readFileSync(resolve(ROOT, 'public/models/manifest.json'), 'utf8')) as { models: string[] };
const id = opt('model', manifest.models[0]);
const K = Number(opt('candidates', String(DEFAULT_SEQUENCE_OPTIONS.candidates)));
const nSteps = Number(opt('steps', '15'));
const repeats = Number(opt('repeats', '3'));
const median = (a: number[]) => [...a].sort((x, y) => x - y)[Math.floor(a.length / 2)];

const { base, fetch } = diskFetch();
const model = await ActFormerModel.load({ baseUrl: base, id, fetch, backend: 'wasm', getOrt: loadOrtWeb });
const seq = sequenceModel(model);
const classes = model.meta.classes;
const steps: SequenceStep[] = Array.from({ length: nSteps }, (_, i) => ({ action: i % classes.length, seed: null, frames: null }));
const opts = { ...DEFAULT_SEQUENCE_OPTIONS, candidates: K };
const frames = sequenceLength(steps, model.meta.frames, opts);
console.log(`sequence bench — ${id}, ${nSteps} steps, K = ${K}: ${frames} frames = ${(frames / model.meta.fps).toFixed(1)} s; WASM, 1 thread, median of ${repeats}`);

// warm the WASM code and the batch sizes used
await model.generate(0, 1, 1);
await model.generate(0, 1, K);
await model.generate(0, 1, 1);
await model.generate(0, 1, K);

const first: number[] = [], whole: number[] = [], single: number[] = [];
for (let r = 0; r < repeats; r++) {
  let t0 = performance.now();
  await model.generate(0, 100 + r, 1);
  single.push(performance.now() - t0);
  t0 = performance.now();
  let firstMs = NaN;
  await composeSequence(seq, steps, { ...opts, seed: 1000 * r }, { onPartial: () => { if (Number.isNaN(firstMs)) firstMs = performance.now() - t0; } });
  whole.push(performance.now() - t0);
  first.push(firstMs);
}

// the maths alone: every run answered from memory
const cache = new Map<string, Float32Array>();
const recording: SequenceModel = { ...seq, run: async (c, s, b) => { const j = await seq.run(c, s, b); cache.set(`${c}:${s}:${b}`, j); return j; } };
const replay: SequenceModel = { ...seq, run: async (c, s, b) => cache.get(`${c}:${s}:${b}`)! };
const full = { ...opts, loop: true, inPlace: true, footCleanup: true };
await composeSequence(recording, steps, full);
const maths: number[] = [], mathsPlain: number[] = [];
for (let r = 0; r < Math.max(5, repeats); r++) {
  let t0 = performance.now();
  await composeSequence(replay, steps, full);
  maths.push(performance.now() - t0);
  t0 = performance.now();
  await composeSequence(replay, steps, opts);
  mathsPlain.push(performance.now() - t0);
}
await model.dispose();

const row = (name: string, ms: number, target: string) => console.log(`${name.padEnd(58)} ${ms.toFixed(0).padStart(6)} ms   ${target}`);
row('one clip (B = 1), for scale', median(single), '');
row('request → first step playable', median(first), 'target ≤ 500 ms');
row(`request → whole sequence (${nSteps} steps, ${K} candidates each)`, median(whole), 'target ≤ 2000 ms');
row('joins + candidate scoring alone (no model runs)', median(mathsPlain), '');
row('joins + loop + in place + foot cleanup alone', median(maths), 'target ≤ 50 ms');

if (!args.includes('--no-browser') && K === DEFAULT_SEQUENCE_OPTIONS.candidates) {
  execFileSync('npx', ['vite', 'build', '--logLevel', 'warn'], { cwd: ROOT, stdio: 'inherit' });
  const server = await startPreview();
  const browser = await launchBrowser();
  try {
    const ctx = await newAppContext(browser, { viewport: { width: 1280, height: 800 } });
    const page = await ctx.newPage();
    await page.goto(`${server.url}?model=${id}&seed=1&backend=wasm`);
    await page.waitForFunction(() => window.__actformer?.isReady, null, { timeout: 120_000 });
    const times: { firstMs: number; wholeMs: number; frames: number; parts: number }[] = [];
    for (let r = 0; r <= repeats; r++) {
      // a fresh sequence each time (another seed for step 0), the first one warms the page up
      const text = formatSequence(steps.map((s, i) => (i === 0 ? { ...s, seed: 1000 + r } : s)), classes);
      times.push(await page.evaluate((t) => window.__actformer!.timeSequence(t), text));
    }
    const timed = times.slice(1);
    console.log(`\nin the page (headless Chromium, WASM), median of ${timed.length} after one warm-up; ${timed[0].frames} frames in ${timed[0].parts} parts:`);
    row('request → first step on screen', median(timed.map((t) => t.firstMs)), 'target ≤ 500 ms');
    row('request → whole sequence on screen', median(timed.map((t) => t.wholeMs)), 'target ≤ 2000 ms');
    await ctx.close();
  } finally {
    await browser.close();
    await server.close();
  }
}
