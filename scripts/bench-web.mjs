#!/usr/bin/env node
/**
 * `npm run bench` — timings of the browser runtime (a script, not a test):
 *  1. Node: onnxruntime-web (WASM, 1 thread) vs onnxruntime-node (CPU EP, 1 thread and all cores)
 *     on the same ONNX file, B = 1 and B = 8: ms per run, ms per sample, ratio, GFLOP/s.
 *     FLOPs per sample come from an onnxruntime-node profile of the unoptimised graph
 *     (2·M·K·N for MatMul/Gemm, 2·out·Cin·k for Conv).
 *  2. Headless Chromium (system binary, --enable-unsafe-webgpu) against `vite preview`:
 *     WebGPU vs WASM per-run times (B = 1, B = 8), and page-load-to-first-motion.
 *
 * Options: --model ID (default: first in the manifest), --runs N (default 10), --no-browser,
 *          --no-node, --loads N (page loads for first-motion timing, default 5).
 * onnxruntime-node is a devDependency; install with ONNXRUNTIME_NODE_INSTALL=skip (its CPU
 * binaries ship in the package; the variable only skips the optional GPU download).
 */
import { execFileSync } from 'node:child_process';
import { createHash } from 'node:crypto';
import { mkdtempSync, readdirSync, readFileSync, rmSync } from 'node:fs';
import { cpus, tmpdir } from 'node:os';
import { join, resolve, dirname } from 'node:path';
import { fileURLToPath } from 'node:url';

const ROOT = resolve(dirname(fileURLToPath(import.meta.url)), '..');
const args = process.argv.slice(2);
const opt = (name, dflt) => {
  const i = args.indexOf(`--${name}`);
  return i >= 0 && args[i + 1] && !args[i + 1].startsWith('--') ? args[i + 1] : dflt;
};
const flag = (name) => args.includes(`--${name}`);
const PUBLIC = resolve(ROOT, process.env.ACTFORMER_PUBLIC_DIR || 'public');
const manifest = JSON.parse(readFileSync(join(PUBLIC, 'models/manifest.json'), 'utf8'));
const MODEL = opt('model', manifest.models[0]);
const RUNS = Number(opt('runs', 10));
const LOADS = Number(opt('loads', 5));
const meta = JSON.parse(readFileSync(join(PUBLIC, `models/${MODEL}.json`), 'utf8'));
const bytes = readFileSync(join(PUBLIC, 'models', meta.onnx.file));
if (createHash('sha256').update(bytes).digest('hex') !== meta.onnx.sha256) throw new Error(`${meta.onnx.file}: sha256 mismatch`);

const { seededNoise } = await loadNoise();
const median = (a) => { const s = [...a].sort((x, y) => x - y); return s.length % 2 ? s[(s.length - 1) >> 1] : (s[s.length / 2 - 1] + s[s.length / 2]) / 2; };
const fmt = (x, d = 2) => (x === undefined || Number.isNaN(x) ? '—' : x.toFixed(d));

console.log(`ActFormer web bench — model ${MODEL} (${(bytes.length / 1e6).toFixed(2)} MB, P=${meta.persons}, T=${meta.frames}, Z=${meta.latent_size})`);
console.log(`machine: ${cpus().length} × ${cpus()[0]?.model ?? 'CPU'}, Node ${process.version}\n`);

/** Load src/noise.ts without a TS toolchain at run time: vite's ssrLoadModule. */
async function loadNoise() {
  const { createServer } = await import('vite');
  const server = await createServer({ root: ROOT, logLevel: 'error', server: { middlewareMode: true, hmr: false }, appType: 'custom', optimizeDeps: { noDiscovery: true, include: [] } });
  try {
    return await server.ssrLoadModule('/src/noise.ts');
  } finally {
    await server.close();
  }
}

function feeds(Tensor, batch, seed = 1) {
  return {
    class_id: new Tensor('int64', BigInt64Array.from({ length: batch }, () => 0n), [batch]),
    noise: new Tensor('float32', seededNoise(seed, batch, meta.latent_size, meta.frames), [batch, meta.latent_size, meta.frames]),
  };
}

/** Median ms of session.run(feed) after the warm-up: RUNS runs (at least 3, within 20 s). */
async function timeRuns(session, feed) {
  await warmUp(() => session.run(feed));
  const ms = [];
  const budget = performance.now() + 20_000;
  for (let i = 0; i < RUNS && (i < 3 || performance.now() < budget); i++) {
    const t = performance.now();
    await session.run(feed);
    ms.push(performance.now() - t);
  }
  return median(ms);
}

const timeSession = (session, Tensor, batch) => timeRuns(session, feeds(Tensor, batch));

/** V8 first runs WASM from its baseline compiler and swaps in optimised code in the background:
 * time only after >= 2 s of runs (2 warm-up runs measured 33 ms instead of 17 ms at B = 1). */
async function warmUp(run) {
  const until = performance.now() + 2000;
  for (let i = 0; i < 3 || performance.now() < until; i++) await run();
}

/** The generator's matrix products alone (built here by scripts/diagnostics/make_gemm_probe.py):
 * how close WASM SIMD gets to native on pure GEMM bounds the ratio. */
async function gemmProbe(ortWeb, ortNode) {
  const dir = mkdtempSync(join(tmpdir(), 'actformer-gemm-'));
  const file = join(dir, 'gemm-probe.onnx');
  execFileSync(join(ROOT, '.venv/bin/python'), [join(ROOT, 'scripts/diagnostics/make_gemm_probe.py'), file], { stdio: 'inherit' });
  const bytes = readFileSync(file);
  rmSync(dir, { recursive: true, force: true });
  const rand = (n) => Float32Array.from({ length: n }, (_, i) => Math.sin(i * 12.9898) * 0.05);
  const rows = [];
  for (const M of [122, 976]) { // one sample's tokens (P=2: 2 x 61), and B = 8
    const flops = 8 * 2 * M * 200 * 600;
    const out = { M };
    for (const [name, rt, opts] of [['wasm', ortWeb, { executionProviders: ['wasm'] }], ['node', ortNode, { intraOpNumThreads: 1, interOpNumThreads: 1 }]]) {
      const s = await rt.InferenceSession.create(bytes, opts);
      const feed = { x: new rt.Tensor('float32', rand(M * 200), [M, 200]), w1: new rt.Tensor('float32', rand(120000), [200, 600]), w2: new rt.Tensor('float32', rand(120000), [600, 200]) };
      out[name] = flops / ((await timeRuns(s, feed)) / 1000) / 1e9;
      await s.release?.();
    }
    rows.push(out);
  }
  console.log('GEMM alone (the generator\'s [M,200]x[200,600] and [M,600]x[600,200] products, 1 thread):');
  for (const r of rows) console.log(`  M=${String(r.M).padStart(4)}: WASM ${fmt(r.wasm, 1)} GFLOP/s, node ${fmt(r.node, 1)} GFLOP/s -> web÷node ${fmt(r.node / r.wasm)}× (the floor for a GEMM-bound model)`);
  console.log('');
}

/** FLOPs of one B=1 run from an onnxruntime-node profile of the unoptimised graph. */
async function flopsPerSample(ortNode) {
  const dir = mkdtempSync(join(tmpdir(), 'actformer-prof-'));
  try {
    const s = await ortNode.InferenceSession.create(bytes, {
      graphOptimizationLevel: 'disabled', enableProfiling: true, profileFilePrefix: join(dir, 'p'), intraOpNumThreads: 1,
    });
    await s.run(feeds(ortNode.Tensor, 1));
    s.endProfiling();
    await s.release?.();
    const file = readdirSync(dir).find((f) => f.endsWith('.json'));
    if (!file) return { flops: NaN, byOp: {} };
    const events = JSON.parse(readFileSync(join(dir, file), 'utf8'));
    const byOp = {};
    let flops = 0;
    const seen = new Set();
    for (const e of events) {
      if (e.cat !== 'Node' || !e.args?.op_name || !e.name.endsWith('_kernel_time')) continue;
      const key = e.name;
      if (seen.has(key)) continue; // one run profiled; dedupe defensively
      seen.add(key);
      const shapes = (e.args.input_type_shape ?? []).map((o) => Object.values(o)[0]);
      const out = (e.args.output_type_shape ?? []).map((o) => Object.values(o)[0])[0] ?? [];
      const prod = (a) => a.reduce((x, y) => x * y, 1);
      let f = 0;
      const op = e.args.op_name;
      // The profile lists only non-constant inputs: a weight operand has no shape there.
      if ((op === 'MatMul' || op === 'FusedMatMul' || op === 'Gemm') && shapes.length >= 1 && out.length >= 2) {
        const A = shapes[0];
        const M = out[out.length - 2];
        const K = A.length >= 2 && A[A.length - 2] !== M ? A[A.length - 2] : A[A.length - 1];
        f = 2 * prod(out) * K;
      } else if (op === 'Conv' && shapes.length >= 2) {
        const W = shapes[1];
        f = 2 * prod(out) * prod(W.slice(1));
      } else if (op === 'Einsum' && shapes.length >= 1) {
        // Lower bound of the iteration space (exact for batched mat-vec style contractions).
        f = 2 * Math.max(prod(out), ...shapes.map(prod));
      }
      if (f) { flops += f; byOp[op] = (byOp[op] ?? 0) + f; }
    }
    return { flops, byOp };
  } finally {
    rmSync(dir, { recursive: true, force: true });
  }
}

async function nodeBench() {
  const ortWeb = await import('onnxruntime-web');
  ortWeb.env.wasm.numThreads = 1;
  ortWeb.env.logLevel = 'error';
  let ortNode = null;
  try {
    ortNode = (await import('onnxruntime-node')).default ?? (await import('onnxruntime-node'));
  } catch (e) {
    console.log(`onnxruntime-node unavailable (${e.message}); install dev dependencies with ONNXRUNTIME_NODE_INSTALL=skip npm ci`);
  }
  const { flops, byOp } = ortNode ? await flopsPerSample(ortNode) : { flops: NaN, byOp: {} };
  if (Number.isFinite(flops)) {
    console.log(`FLOPs per sample (MatMul/Gemm/Conv/Einsum, unoptimised graph): ${(flops / 1e9).toFixed(3)} GFLOP  ${Object.entries(byOp).map(([k, v]) => `${k} ${(v / 1e9).toFixed(3)}`).join(', ')}\n`);
  }
  if (ortNode) await gemmProbe(ortWeb, ortNode);
  const web = await ortWeb.InferenceSession.create(bytes, { executionProviders: ['wasm'], graphOptimizationLevel: 'all' });
  const rows = [];
  const nodes = [];
  if (ortNode) {
    nodes.push(['onnxruntime-node, 1 thread', await ortNode.InferenceSession.create(bytes, { graphOptimizationLevel: 'all', intraOpNumThreads: 1, interOpNumThreads: 1 })]);
    nodes.push([`onnxruntime-node, ${cpus().length} threads`, await ortNode.InferenceSession.create(bytes, { graphOptimizationLevel: 'all' })]);
  }
  for (const B of [1, 8]) {
    const wms = await timeSession(web, ortWeb.Tensor, B);
    rows.push({ runtime: 'onnxruntime-web WASM, 1 thread', B, ms: wms });
    for (const [name, s] of nodes) rows.push({ runtime: name, B, ms: await timeSession(s, ortNode.Tensor, B), vsWeb: wms });
  }
  console.log('Node.js (same ONNX file, fp32):');
  console.log(`${'runtime'.padEnd(34)} ${'B'.padStart(2)} ${'ms/run'.padStart(9)} ${'ms/sample'.padStart(10)} ${'GFLOP/s'.padStart(8)} ${'web÷node'.padStart(9)}`);
  for (const r of rows) {
    const gf = (flops * r.B) / (r.ms / 1000) / 1e9;
    console.log(`${r.runtime.padEnd(34)} ${String(r.B).padStart(2)} ${fmt(r.ms).padStart(9)} ${fmt(r.ms / r.B).padStart(10)} ${fmt(gf).padStart(8)} ${(r.vsWeb ? `${fmt(r.vsWeb / r.ms)}×` : '').padStart(9)}`);
  }
  await web.release();
  for (const [, s] of nodes) await s.release?.();
  console.log('');
  return { flops };
}

async function browserBench(flops) {
  // always build: a stale dist/ would time yesterday's page
  execFileSync('npx', ['vite', 'build', '--logLevel', 'warn'], { cwd: ROOT, stdio: 'inherit' });
  const { launchBrowser, newAppContext, startPreview } = await import('../tests/e2e/lib.ts');
  const server = await startPreview();
  const results = [];
  try {
    // Page load → first motion drawn, fresh browser context (empty cache) each time, in automatic
    // backend mode: without any WebGPU adapter, and with a software one (SwiftShader) present.
    // The first motion must not depend on the adapter (WASM first, WebGPU timed afterwards).
    console.log(`Headless Chromium, vite preview on localhost (${server.url}):`);
    // Both browsers are open at once and their loads interleave (one, then the other): run one
    // after the other, the second set was ~0.3 s slower whichever it was (measured both ways).
    const variants = [['no WebGPU adapter', {}], ['software WebGPU adapter present', { webgpu: true }]];
    const browsers = await Promise.all(variants.map(([, opts]) => launchBrowser(opts)));
    const loads = variants.map(() => []);
    try {
      for (let i = 0; i < LOADS; i++) {
        for (const [v, browser] of browsers.entries()) {
          const ctx = await newAppContext(browser, { viewport: { width: 1280, height: 800 } });
          const page = await ctx.newPage();
          await page.goto(`${server.url}?model=${MODEL}&seed=${i + 1}`);
          await page.waitForFunction(() => window.__actformer?.firstMotionMs() != null, null, { timeout: 120_000 });
          loads[v].push(await page.evaluate(() => ({ first: window.__actformer.firstMotionMs(), backend: window.__actformer.state().backendInUse })));
          await ctx.close();
        }
      }
    } finally {
      await Promise.all(browsers.map((b) => b.close()));
    }
    for (const [v, [label]] of variants.entries()) {
      const firstMs = median(loads[v].map((l) => l.first));
      console.log(`page load → first motion drawn, ${label}: median ${firstMs.toFixed(0)} ms over ${LOADS} cold loads [${loads[v].map((l) => l.first.toFixed(0)).join(', ')}] (${loads[v][0]?.backend}; target ≤ 1500 ms)`);
    }

    // Drawing: one frame rendered and read back (the read waits for the GPU process), per quality,
    // in one page; with a software GL (SwiftShader here) the fast quality is what the page picks.
    {
      const browser = await launchBrowser({});
      try {
        const ctx = await newAppContext(browser, { viewport: { width: 1280, height: 800 } });
        const page = await ctx.newPage();
        await page.goto(`${server.url}?model=${MODEL}&seed=1&backend=wasm`);
        await page.waitForFunction(() => window.__actformer?.isReady, null, { timeout: 120_000 });
        const r = await page.evaluate(() => {
          const mr = window.__actformer.renderer();
          const gl = mr.renderer.getContext();
          const px = new Uint8Array(4);
          const frame = () => {
            const t = [];
            for (let i = 0; i < 11; i++) {
              const a = performance.now();
              mr.renderer.render(mr.scene, mr.camera);
              gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
              if (i >= 2) t.push(performance.now() - a);
            }
            return t.sort((x, y) => x - y)[4];
          };
          const picked = mr.quality;
          const ms = { detailed: [], fast: [] };
          for (const q of ['detailed', 'fast', 'detailed', 'fast']) { mr.setQuality(q); ms[q].push(frame()); }
          mr.setQuality(picked);
          const info = window.__actformer.events.find((e) => e.kind === 'renderer')?.text ?? '';
          return { picked, ms, info, antialias: gl.getContextAttributes().antialias, size: [gl.drawingBufferWidth, gl.drawingBufferHeight] };
        });
        const best = (a) => Math.min(...a);
        console.log(`drawing (${r.info}; context antialias ${r.antialias}, ${r.size.join('×')} px at the picked quality): detailed ${r.ms.detailed.map((x) => x.toFixed(0)).join('/')} ms, fast ${r.ms.fast.map((x) => x.toFixed(0)).join('/')} ms per frame -> fast ${(best(r.ms.detailed) / best(r.ms.fast)).toFixed(1)}× cheaper (best of each); the page picked ${r.picked}`);
        await ctx.close();
      } finally {
        await browser.close();
      }
    }

    const gpu = await launchBrowser({ webgpu: true });
    try {
      const ctx = await newAppContext(gpu, { viewport: { width: 960, height: 600 } });
      const page = await ctx.newPage();
      await page.goto(`${server.url}?model=${MODEL}&seed=1&backend=webgpu&fp16=0`);
      await page.waitForFunction(() => window.__actformer?.isReady || window.__actformer?.state().error, null, { timeout: 300_000 });
      const st = await page.evaluate(() => window.__actformer.state());
      const adapter = await page.evaluate(async () => {
        const a = await navigator.gpu?.requestAdapter();
        const i = a?.info ?? {};
        return [i.vendor, i.architecture, i.device, i.description].filter(Boolean).join(' ');
      });
      const emulated = /swiftshader/i.test(adapter);
      for (const backend of st.backendInUse === 'webgpu' ? ['webgpu', 'wasm'] : ['wasm']) {
        if (backend === 'wasm') await page.evaluate(() => window.__actformer.setBackend('wasm'));
        // SwiftShader (CPU-emulated WebGPU) is very slow: one warm-up and two timed runs there.
        const runs = backend === 'webgpu' && emulated ? 3 : Math.max(3, Math.min(RUNS, 6));
        for (const B of [1, 8]) {
          const r = await page.evaluate(([b, n]) => window.__actformer.bench(b, n), [B, runs]);
          results.push({ backend: r.backend, B, ms: median(r.msPerRun.slice(1)), first: r.msPerRun[0] });
        }
      }
      if (st.backendInUse !== 'webgpu') {
        const why = await page.evaluate(() => window.__actformer.events.filter((e) => e.kind === 'backend').map((e) => e.text).join('; '));
        console.log(`WebGPU NOT available in headless Chromium here (${why}); only WASM measured.`);
      } else {
        console.log(`WebGPU adapter: ${adapter || 'unknown'}${emulated ? ' (SwiftShader = CPU emulation: these WebGPU numbers say nothing about a real GPU)' : ''}`);
      }
      await ctx.close();
    } finally {
      await gpu.close();
    }
    console.log(`${'backend'.padEnd(8)} ${'B'.padStart(2)} ${'first run'.padStart(10)} ${'ms/run'.padStart(9)} ${'ms/sample'.padStart(10)} ${'GFLOP/s'.padStart(8)}`);
    for (const r of results) {
      const gf = (flops * r.B) / (r.ms / 1000) / 1e9;
      console.log(`${r.backend.padEnd(8)} ${String(r.B).padStart(2)} ${fmt(r.first, 1).padStart(10)} ${fmt(r.ms).padStart(9)} ${fmt(r.ms / r.B).padStart(10)} ${fmt(gf).padStart(8)}`);
    }
    const g1 = results.find((r) => r.backend === 'webgpu' && r.B === 1), w1 = results.find((r) => r.backend === 'wasm' && r.B === 1);
    if (g1 && w1) console.log(`WebGPU ÷ WASM time (B=1): ${(g1.ms / w1.ms).toFixed(2)}×`);
  } finally {
    await server.close();
  }
}

const { flops } = flag('no-node') ? { flops: NaN } : await nodeBench();
if (!flag('no-browser')) await browserBench(flops);
