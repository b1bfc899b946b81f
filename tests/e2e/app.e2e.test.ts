/**
 * Browser tests: the built app (dist/) under `vite preview` on 127.0.0.1, driven through
 * playwright-core in the system Chromium (headless). Run: `npm run test:e2e` (builds first).
 * Screenshots go to test-results/. Set E2E_REQUIRE_WEBGPU=1 to fail (not skip) without WebGPU.
 */
import assert from 'node:assert/strict';
import { readFileSync } from 'node:fs';
import { resolve } from 'node:path';
import { after, before, describe, it } from 'node:test';
import type { Browser, Page, Route } from 'playwright-core';
import type { ModelMeta } from '../../src/model';
import { launchBrowser, newAppContext, openApp, resultsDir, ROOT, startPreview, startSubpathServer } from './lib';

type Server = Awaited<ReturnType<typeof startPreview>>;

const publicDir = resolve(ROOT, process.env.ACTFORMER_PUBLIC_DIR || 'public');
const manifest = JSON.parse(readFileSync(resolve(publicDir, 'models/manifest.json'), 'utf8')) as { models: string[] };
const readMeta = (id: string): ModelMeta => JSON.parse(readFileSync(resolve(publicDir, `models/${id}.json`), 'utf8'));
// The deep tests run on the first multi-person model (the page's hardest case: several figures,
// one BVH per person); the others are loaded by the "every model" test.
const MODEL = manifest.models.find((id) => readMeta(id).persons > 1) ?? manifest.models[0];
const META = readMeta(MODEL);
const ACTION = META.classes[Math.min(1, META.classes.length - 1)];
const OUT = resultsDir();

let server: Server;
let browser: Browser;

before(async () => {
  server = await startPreview();
  browser = await launchBrowser();
});
after(async () => {
  await browser?.close();
  await server?.close();
});

/** The last motion the page generated (fails the test when there is none). */
async function last(page: Page) {
  const r = await page.evaluate(() => window.__actformer!.last());
  assert.ok(r, 'the page has generated no motion');
  return r;
}
/** Console errors and uncaught exceptions among a page's logs (openApp collects them). */
const consoleErrors = (logs: string[]) => logs.filter((l) => l.startsWith('[error]') || l.startsWith('[pageerror]'));
/** An element's text ('' when it has none). */
const text = async (page: Page, selector: string) => (await page.textContent(selector)) ?? '';
const attribute = async (page: Page, selector: string, name: string) => (await page.getAttribute(selector, name)) ?? '';
const appState = (page: Page) => page.evaluate(() => window.__actformer!.state());

/** Presentation times (ms) of the SimpleBlocks of a WebM file, walking its EBML tree (Segment → Cluster). */
function webmBlockTimes(bytes: Uint8Array): number[] {
  const vint = (at: number, keepMarker: boolean) => {
    const len = Math.clz32(bytes[at]) - 23;  // leading zeros of the first byte + 1
    let v = keepMarker ? bytes[at] : bytes[at] & (0xff >> len);
    for (let k = 1; k < len; k++) v = v * 256 + bytes[at + k];
    return { v, len };
  };
  const times: number[] = [];
  const walk = (from: number, to: number, clusterMs: number) => {
    for (let at = from; at < to;) {
      const id = vint(at, true), size = vint(at + id.len, false);
      const body = at + id.len + size.len, end = body + size.v;
      if (id.v === 0x18538067 || id.v === 0x1f43b675) walk(body, Math.min(end, to), clusterMs);  // Segment, Cluster
      else if (id.v === 0xe7) clusterMs = Number([...bytes.subarray(body, end)].reduce((a, b) => a * 256 + b, 0));  // Timecode
      else if (id.v === 0xa3) {  // SimpleBlock: track number, int16 time relative to the cluster, flags
        const track = vint(body, false);
        times.push(clusterMs + new DataView(bytes.buffer, bytes.byteOffset + body + track.len, 2).getInt16(0));
      }
      at = end;
    }
  };
  walk(0, bytes.length, 0);
  return times;
}

function maxAbsDiff(a: ArrayLike<number>, b: ArrayLike<number>) {
  assert.equal(a.length, b.length);
  let m = 0;
  for (let i = 0; i < a.length; i++) m = Math.max(m, Math.abs(a[i] - b[i]));
  return m;
}

/** Mean/variance of a PNG's luminance, decoded in the page (no PNG library needed). */
async function pixelStats(page: Page, png: Buffer) {
  return page.evaluate(async (b64) => {
    const blob = await (await fetch(`data:image/png;base64,${b64}`)).blob();
    const bmp = await createImageBitmap(blob);
    const c = new OffscreenCanvas(bmp.width, bmp.height);
    const ctx = c.getContext('2d')!;
    ctx.drawImage(bmp, 0, 0);
    const d = ctx.getImageData(0, 0, bmp.width, bmp.height).data;
    let s = 0, s2 = 0, n = 0;
    const colours = new Set();
    for (let i = 0; i < d.length; i += 4 * 7) {
      const y = 0.299 * d[i] + 0.587 * d[i + 1] + 0.114 * d[i + 2];
      s += y; s2 += y * y; n++;
      colours.add((d[i] >> 4) << 8 | (d[i + 1] >> 4) << 4 | (d[i + 2] >> 4));
    }
    const mean = s / n;
    return { mean, variance: s2 / n - mean * mean, colours: colours.size };
  }, png.toString('base64'));
}

describe(`app on WASM (model ${MODEL})`, () => {
  it('loads, generates the URL’s action and seed, draws a non-blank canvas', async () => {
    const { page, context, logs, external } = await openApp(browser, server.url, { query: `?model=${MODEL}&action=${encodeURIComponent(ACTION.name)}&seed=42&backend=wasm` });
    try {
      const st = await appState(page);
      assert.deepEqual(external, [], 'the page must not fetch anything from outside the site');
      assert.equal(st.error, null, `error shown: ${st.error}\n${logs.join('\n')}`);
      assert.equal(st.backendInUse, 'wasm');
      const r = await last(page);
      assert.deepEqual(r.dims, [1, META.persons, META.frames, 25, 3]);
      assert.equal(r.classId, ACTION.index);
      assert.deepEqual(r.seeds, [42]);
      assert.ok(r.joints.every(Number.isFinite));
      assert.match(await text(page, '#status-backend'), /WASM/);
      assert.match(await text(page, '#status-time'), /ms/);
      assert.match(await text(page, '#credit'), /Motion data/);
      await page.waitForTimeout(400);
      const png = await page.locator('#view').screenshot({ path: resolve(OUT, 'e2e-wasm-canvas.png') });
      await page.screenshot({ path: resolve(OUT, 'e2e-wasm-page.png') });
      const stats = await pixelStats(page, png);
      assert.ok(stats.variance > 40 && stats.colours > 20, `canvas looks blank: ${JSON.stringify(stats)}`);
      assert.deepEqual(consoleErrors(logs), [], 'the console must stay free of errors');
    } finally {
      await context.close();
    }
  });

  it('picks an action and a seed through the controls; the URL follows and round-trips', async () => {
    const { page, context } = await openApp(browser, server.url, { query: `?model=${MODEL}&seed=7&backend=wasm` });
    try {
      const target = META.classes[META.classes.length - 1];
      await page.selectOption('#action', String(target.index));
      await page.waitForFunction((i) => window.__actformer!.last()?.classId === i, target.index);
      await page.fill('#seed', '123456');
      await page.press('#seed', 'Enter');
      await page.waitForFunction(() => window.__actformer!.last()?.seeds[0] === 123456);
      const q = new URL(page.url()).searchParams;
      assert.equal(q.get('model'), MODEL);
      assert.equal(q.get('action'), target.name);
      assert.equal(q.get('seed'), '123456');
      const before = (await last(page)).joints;
      await page.reload();
      await page.waitForFunction(() => window.__actformer?.isReady);
      const st = await appState(page);
      assert.equal(st.model, MODEL);
      assert.equal(st.action, target.index);
      assert.equal(st.seed, 123456);
      assert.equal(maxAbsDiff((await last(page)).joints, before), 0, 'same URL → same motion');
    } finally {
      await context.close();
    }
  });

  it('falls back from unknown model/action and a bad seed with visible notices', async () => {
    const { page, context } = await openApp(browser, server.url, { query: '?model=no-such-model&action=moonwalk&seed=banana&backend=wasm' });
    try {
      const st = await appState(page);
      assert.equal(st.model, manifest.models[0]); // the default: the manifest's first model
      assert.equal(st.action, 0);
      const notices = await page.locator('.notice').allTextContents();
      const text = notices.join('\n');
      assert.match(text, /no-such-model/);
      assert.match(text, /moonwalk/);
      assert.match(text, /banana/);
      await page.screenshot({ path: resolve(OUT, 'e2e-notices.png') });
    } finally {
      await context.close();
    }
  });

  it('reduces an out-of-range seed modulo 2^32 and rejects garbage typed into the seed box', async () => {
    const { page, context } = await openApp(browser, server.url, { query: `?model=${MODEL}&seed=4294967297&backend=wasm` });
    try {
      assert.equal((await appState(page)).seed, 1);
      assert.match((await page.locator('.notice').allTextContents()).join('\n'), /reduced/);
      await page.fill('#seed', '12abc');
      await page.press('#seed', 'Enter');
      assert.equal(await page.getAttribute('#seed', 'aria-invalid'), 'true');
      assert.match(await text(page, '#seed-msg'), /whole number/);
      assert.equal((await appState(page)).seed, 1);
    } finally {
      await context.close();
    }
  });

  it('keyboard: Space pauses, arrows step a frame, R draws a new seed', async () => {
    const { page, context } = await openApp(browser, server.url, { query: `?model=${MODEL}&seed=3&backend=wasm` });
    try {
      await page.click('#view');
      await page.keyboard.press('Space');
      assert.match(await attribute(page, '#play', 'aria-label'), /Play/);
      const f0 = await page.evaluate(() => window.__actformer!.frame());
      await page.keyboard.press('ArrowRight');
      assert.equal(await page.evaluate(() => window.__actformer!.frame()), (f0 + 1) % META.frames);
      await page.keyboard.press('ArrowLeft');
      assert.equal(await page.evaluate(() => window.__actformer!.frame()), f0);
      await page.keyboard.press('r');
      await page.waitForFunction(() => window.__actformer!.last()?.seeds[0] !== 3);
      assert.notEqual((await appState(page)).seed, 3);
    } finally {
      await context.close();
    }
  });

  it('variations: N seeds in one batched run equal the single runs', async () => {
    const { page, context } = await openApp(browser, server.url, { query: `?model=${MODEL}&seed=4294967294&n=3&backend=wasm` });
    try {
      const batch = await last(page);
      assert.equal(batch.dims[0], 3);
      assert.deepEqual(batch.seeds, [4294967294, 4294967295, 0]);
      assert.equal(await page.locator('.figure-label').count(), 3);
      // seeds read left to right on screen, whichever way the figures face
      await page.waitForTimeout(300);
      const labels = await page.$$eval('.figure-label', (els) => els.map((el) => ({ text: el.textContent ?? '', x: el.getBoundingClientRect().left })));
      const byX = [...labels].sort((a, b) => a.x - b.x).map((l) => l.text);
      assert.deepEqual(byX, ['seed 4294967294', 'seed 4294967295', 'seed 0']);
      await page.screenshot({ path: resolve(OUT, 'e2e-variations.png') });
      const n = batch.joints.length / 3;
      await page.evaluate(() => window.__actformer!.generate({ variations: 1, seed: 0 }));
      const single = await last(page);
      assert.ok(maxAbsDiff(single.joints, batch.joints.slice(2 * n)) <= 1e-5);
    } finally {
      await context.close();
    }
  });

  it('downloads JSON, NPY, GLB and BVH files that match the shown motion', async () => {
    const { page, context } = await openApp(browser, server.url, { query: `?model=${MODEL}&seed=11&backend=wasm` });
    try {
      const r = await last(page);
      const grab = async (selector: string, timeout = 30_000) => {
        const [dl] = await Promise.all([page.waitForEvent('download', { timeout }), page.click(selector)]);
        const path = resolve(OUT, `download-${dl.suggestedFilename()}`);
        await dl.saveAs(path);
        return { name: dl.suggestedFilename(), bytes: readFileSync(path) };
      };
      const json = await grab('[data-download="json"]');
      assert.match(json.name, new RegExp(`^${MODEL}_.*_seed11\\.json$`));
      const doc = JSON.parse(json.bytes.toString('utf8'));
      assert.equal(doc.seed, 11);
      assert.ok(maxAbsDiff(doc.joints.flat(3), r.joints) <= 1e-6);
      const npy = await grab('[data-download="npy"]');
      assert.equal(npy.bytes.subarray(1, 6).toString('latin1'), 'NUMPY');
      const glb = await grab('[data-download="glb"]');
      assert.equal(glb.bytes.subarray(0, 4).toString('latin1'), 'glTF');
      const bvh = await grab('[data-download="bvh"][data-person="0"]');
      assert.ok(bvh.bytes.toString('utf8').startsWith('HIERARCHY\nROOT '));
      assert.equal(await page.locator('[data-download="bvh"]').count(), META.persons);
      // a video of the view: WebM (EBML magic), every frame of the clip encoded one by one
      const video = await grab('[data-download="webm"]', 180_000);  // software GL on a busy CPU: seconds per frame
      assert.match(video.name, /\.webm$/);
      assert.equal(video.bytes.subarray(0, 4).toString('hex'), '1a45dfa3');
      // the browser itself decodes it: a picture of the view's size, the clip's duration
      const decoded = await page.evaluate(async (b64) => {
        const blob = await (await fetch(`data:video/webm;base64,${b64}`)).blob();
        const v = document.createElement('video');
        v.muted = true;
        v.src = URL.createObjectURL(blob);
        await new Promise((ok, fail) => { v.onloadeddata = ok; v.onerror = () => fail(new Error('video does not decode')); });
        return { width: v.videoWidth, height: v.videoHeight, duration: v.duration };
      }, video.bytes.toString('base64'));
      const canvasBox = await page.locator('#view').boundingBox();
      assert.ok(decoded.width > 100 && decoded.height > 100, `decoded video ${JSON.stringify(decoded)} for a view of ${JSON.stringify(canvasBox)}`);
      const clipS = META.frames / META.fps;
      assert.ok(Math.abs(decoded.duration - clipS) <= 1.5 / META.fps, `video lasts ${decoded.duration} s for a ${clipS} s clip`);
      const rec = await page.evaluate(() => window.__actformer!.events.find((e) => e.kind === 'record')?.text ?? '');
      assert.match(rec, new RegExp(`: ${META.frames} frames encoded \\(V_VP[89]\\)`), rec);
      // one block per frame, one frame period apart
      const times = webmBlockTimes(video.bytes);
      assert.equal(times.length, META.frames, `${times.length} video frames in the file for ${META.frames}`);
      const periodMs = 1000 / META.fps;
      assert.ok(times.every((t, i) => Math.abs(t - i * periodMs) <= 1), `frame times ${times.slice(0, 5).join(', ')} …`);
    } finally {
      await context.close();
    }
  });

  it('records a GIF of the whole clip, exports every variation as one ZIP, and Mixamo-named rigs', async () => {
    const { page, context, logs } = await openApp(browser, server.url, { query: `?model=${MODEL}&seed=11&n=3&backend=wasm` });
    try {
      const r = await last(page);
      assert.equal(r.dims[0], 3);
      const grab = async (selector: string) => {
        const [dl] = await Promise.all([page.waitForEvent('download', { timeout: 120_000 }), page.click(selector)]);
        const path = resolve(OUT, `download-${dl.suggestedFilename()}`);
        await dl.saveAs(path);
        return { name: dl.suggestedFilename(), bytes: readFileSync(path) };
      };
      const gif = await grab('[data-download="gif"]');
      assert.equal(gif.bytes.subarray(0, 6).toString('latin1'), 'GIF89a');
      // the browser decodes it: every other frame of the clip, at most 480 px wide
      const decoded = await page.evaluate(async (b64) => {
        const data = Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
        const dec = new ImageDecoder({ data, type: 'image/gif' });
        await dec.tracks.ready;
        const first = await dec.decode({ frameIndex: 0 });
        return { frames: dec.tracks.selectedTrack!.frameCount, width: first.image.displayWidth, height: first.image.displayHeight };
      }, gif.bytes.toString('base64'));
      assert.equal(decoded.frames, Math.ceil(META.frames / 2));
      assert.ok(decoded.width <= 480 && decoded.width > 100 && decoded.height > 50, JSON.stringify(decoded));
      // one ZIP: for each seed its JSON, NPY, GLB and a BVH per person
      const { unzipStore } = await import('../../src/zip');
      const zip = await grab('#downloads-all [data-download="zip"]');
      assert.match(zip.name, /_seeds11-13\.zip$/);
      const files = unzipStore(new Uint8Array(zip.bytes));
      assert.equal(files.length, 3 * (3 + META.persons));
      for (const [b, seed] of [11, 12, 13].entries()) {
        const json = files.find((f) => f.name.endsWith(`_seed${seed}.json`));
        assert.ok(json, `${seed}.json in ${files.map((f) => f.name)}`);
        const doc = JSON.parse(new TextDecoder().decode(json.data));
        assert.equal(doc.seed, seed);
        const n = META.persons * META.frames * 25 * 3;
        assert.ok(maxAbsDiff(doc.joints.flat(3), r.joints.slice(b * n, (b + 1) * n)) <= 1e-6);
        assert.ok(files.some((f) => f.name.endsWith(`_seed${seed}.glb`) && new TextDecoder().decode(f.data.subarray(0, 4)) === 'glTF'));
      }
      // Mixamo bone names for retargeting
      await page.check('#rig-names');
      const bvh = await grab('[data-download="bvh"][data-person="0"]');
      assert.match(bvh.name, /_mixamo\.bvh$/);
      assert.ok(bvh.bytes.toString('utf8').startsWith('HIERARCHY\nROOT Hips\n'));
      assert.match(bvh.bytes.toString('utf8'), /JOINT LeftShoulder\n\s*\{\n\s*OFFSET [^\n]+\n\s*CHANNELS 3 Zrotation Xrotation Yrotation\n\s*JOINT LeftArm/);
      assert.deepEqual(consoleErrors(logs), []);
    } finally {
      await context.close();
    }
  });

  const breakages: [string, (r: Route) => Promise<void>][] = [
    ['missing (404)', (r) => r.fulfill({ status: 404, body: 'not found' })],
    ['corrupt (sha256 mismatch)', async (r) => {
      const res = await r.fetch();
      const body = Buffer.from(await res.body());
      body[body.length >> 1] ^= 0xff;
      await r.fulfill({ response: res, body });
    }],
  ];
  for (const [label, route] of breakages) {
    it(`a ${label} model file shows an error with Retry; the page stays usable`, async () => {
      const context = await newAppContext(browser, { viewport: { width: 1280, height: 800 } });
      const page = await context.newPage();
      let broken = true;
      // Break the fp32 file and the optional fp16 one (the app falls back from fp16 to fp32).
      const files = new RegExp(`/models/(${[META.onnx.file, META.onnx_fp16?.file].filter((f): f is string => !!f).map((f) => f.replace(/[.*+?^${}()|[\]\\]/g, '\\$&')).join('|')})$`);
      await page.route(files, (r) => (broken ? route(r) : r.continue()));
      try {
        await page.goto(`${server.url}?model=${MODEL}&backend=wasm`);
        await page.waitForSelector('#error:not([hidden])', { timeout: 60_000 });
        const msg = await text(page, '#error-text');
        assert.match(msg, label.startsWith('missing') ? /missing/ : /sha256/);
        await page.screenshot({ path: resolve(OUT, `e2e-error-${label.split(' ')[0]}.png`) });
        assert.equal(await page.isEnabled('#model'), true);
        broken = false;
        await page.click('#retry');
        await page.waitForFunction(() => window.__actformer!.last() !== null, null, { timeout: 60_000 });
        assert.equal(await page.isHidden('#error'), true);
      } finally {
        await context.close();
      }
    });
  }

  it('with generate-on-change off, a changed control marks the view out of date until Generate', async () => {
    const { page, context } = await openApp(browser, server.url, { query: `?model=${MODEL}&seed=21&backend=wasm` });
    try {
      assert.equal(await page.isHidden('#stale'), true);
      await page.uncheck('#auto');
      await page.fill('#seed', '22');
      await page.press('#seed', 'Enter');
      await page.waitForSelector('#stale:not([hidden])');
      assert.match(await text(page, '#stale-text'), /seed 21 — not yet .*seed 22/);
      assert.match(page.url(), /seed=22/);                 // the URL says 22, the mark says the view is 21
      assert.deepEqual((await last(page)).seeds, [21]);
      await page.click('#stale-generate');
      await page.waitForSelector('#stale', { state: 'hidden' });
      assert.deepEqual((await last(page)).seeds, [22]);
    } finally {
      await context.close();
    }
  });

  for (const viewport of [{ width: 390, height: 844 }, { width: 360, height: 740 }]) {
    it(`phone ${viewport.width}×${viewport.height}: no sideways scroll, the figure in view, downloads reachable`, async () => {
      const { page, context } = await openApp(browser, server.url, { query: `?model=${MODEL}&seed=12&backend=wasm`, viewport });
      try {
        const widths = await page.evaluate(() => ({ doc: document.documentElement.scrollWidth, body: document.body.scrollWidth, inner: innerWidth }));
        assert.ok(widths.doc <= widths.inner && widths.body <= widths.inner, `page wider than the screen: ${JSON.stringify(widths)}`);
        const view = await page.locator('#view').boundingBox();
        assert.ok(view && view.y < viewport.height * 0.3 && view.y + view.height <= viewport.height && view.height > viewport.height * 0.4,
          `the figure must be visible without scrolling: ${JSON.stringify(view)}`);
        await page.screenshot({ path: resolve(OUT, `e2e-phone-${viewport.width}.png`) });
        const json = page.locator('[data-download="json"]');
        await json.scrollIntoViewIfNeeded();
        assert.equal(await json.isVisible(), true);
        const [dl] = await Promise.all([page.waitForEvent('download'), json.click()]);
        assert.match(dl.suggestedFilename(), /\.json$/);
        const footer = await page.locator('.footer').boundingBox();
        assert.ok(footer && footer.y >= view!.y + view!.height, 'the footer must come after the view, not behind it');
      } finally {
        await context.close();
      }
    });
  }

  it('drawing: fast on a software GL by default, Detailed on request, remembered (frame times: npm run bench)', async () => {
    const { page, context } = await openApp(browser, server.url, { query: `?model=${MODEL}&seed=5&backend=wasm` });
    try {
      const info = await page.evaluate(() => {
        const r = window.__actformer!.renderer()!;
        return { quality: r.quality, antialias: r.renderer.getContextAttributes().antialias, shadows: r.renderer.shadowMap.enabled, log: window.__actformer!.events.filter((e) => e.kind === 'renderer').map((e) => e.text).join('; ') };
      });
      // headless Chromium here draws WebGL with SwiftShader
      assert.match(info.log, /fast drawing \(.*SwiftShader.*, software\)/i);
      assert.deepEqual([info.quality, info.antialias, info.shadows], ['fast', false, false]);
      assert.match(await page.locator('#drawing option[value="auto"]').textContent() ?? '', /fast: this browser draws without a GPU/);
      await page.click('summary:has-text("Settings")');
      await page.selectOption('#drawing', 'detailed');
      assert.deepEqual(await page.evaluate(() => [window.__actformer!.renderer()!.quality, window.__actformer!.renderer()!.renderer.shadowMap.enabled]), ['detailed', true]);
      await page.reload();
      await page.waitForFunction(() => window.__actformer?.isReady);
      assert.equal(await page.evaluate(() => window.__actformer!.renderer()!.quality), 'detailed', 'the choice is remembered');
      assert.equal(await page.inputValue('#drawing'), 'detailed');
    } finally {
      await context.close();
    }
  });

  it('exposes no test hook to ordinary visitors, and still shows motion', async () => {
    const context = await browser.newContext({ viewport: { width: 1280, height: 800 } });
    const page = await context.newPage();
    try {
      await page.goto(`${server.url}?model=${MODEL}&backend=wasm&seed=3`);
      await page.waitForFunction(() => !document.querySelector<HTMLButtonElement>('#generate')?.disabled
        && document.querySelector('#status-time')?.textContent !== '—', null, { timeout: 60_000 });
      assert.equal(await page.evaluate(() => typeof window.__actformer), 'undefined');
      assert.match(await text(page, '#status-time'), /ms/);
    } finally {
      await context.close();
    }
  });

  it('shows download progress while the model file arrives', async () => {
    const context = await newAppContext(browser, { viewport: { width: 1280, height: 800 } });
    const page = await context.newPage();
    let release: () => void = () => {};
    const gate = new Promise<void>((r) => { release = r; });
    await page.route(/\/models\/[^/]+\.onnx$/, async (r) => { await gate; await r.continue(); });
    try {
      await page.goto(`${server.url}?model=${MODEL}&backend=wasm`);
      await page.waitForSelector('#loading:not([hidden])', { timeout: 30_000 });
      assert.match(await text(page, '#loading-text'), /Downloading|Loading/);
      assert.equal(await page.getAttribute('#progress', 'role'), 'progressbar');
      release();
      await page.waitForFunction(() => window.__actformer!.last() !== null, null, { timeout: 60_000 });
      assert.equal(await page.isHidden('#loading'), true);
    } finally {
      release();
      await context.close();
    }
  });

  it('works from a sub-path of a plain static server (relative base)', async () => {
    const sub = await startSubpathServer('/some/sub/path/');
    try {
      const { page, context, external } = await openApp(browser, sub.url, { query: `?model=${MODEL}&seed=5` });
      try {
        assert.equal((await appState(page)).error, null);
        assert.notEqual(await last(page), null);
        assert.deepEqual(external, []);
        assert.ok(page.url().startsWith(sub.url));
      } finally {
        await context.close();
      }
    } finally {
      await sub.close();
    }
  });

  it('every model in the manifest loads and generates in the page', { skip: manifest.models.length < 2 && 'only one model' }, async () => {
    const { page, context } = await openApp(browser, server.url, { query: `?model=${MODEL}&backend=wasm` });
    try {
      for (const id of manifest.models.filter((m) => m !== MODEL)) {
        await page.selectOption('#model', id);
        await page.waitForFunction((m) => window.__actformer!.last()?.modelId === m, id, { timeout: 60_000 });
        assert.equal((await appState(page)).error, null);
      }
      // each model's FID stands beside the held-out floor from its metadata, never a self-comparison
      for (const id of manifest.models) {
        const ev = readMeta(id).evaluation;
        const fid = ev?.generated?.fid_heldout?.mean, floor = ev?.real?.fid_heldout?.mean;
        if (fid === undefined || floor === undefined) continue;
        await page.selectOption('#model', id);
        const info = await text(page, '#model-info');
        assert.ok(info.includes(`motion quality score ${fid.toFixed(1)}, where real motion scores ${floor.toFixed(1)} (lower is better)`), info);
      }
    } finally {
      await context.close();
    }
  });
});

// Sequences run on a model with several actions (the editor's reordering needs two kinds of step).
const SEQ_MODEL = manifest.models.find((id) => readMeta(id).classes.length > 2) ?? MODEL;
const SEQ_META = readMeta(SEQ_MODEL);
const [A0, A1, A2] = [0, 1, 2].map((i) => SEQ_META.classes[i % SEQ_META.classes.length].name);

describe(`sequences (model ${SEQ_MODEL})`, () => {
  /** Wait until the page's sequence has all its steps, and return the last motion. */
  async function wholeSequence(page: Page, text: string) {
    await page.waitForFunction((t) => {
      const l = window.__actformer?.last();
      return l?.sequence?.text === t && l.sequence.complete;
    }, text, { timeout: 60_000 });
    return last(page);
  }

  it('a sequence in the link plays whole: editor rows, its length, downloads of the whole motion, same motion on reload', async () => {
    const seq = `${A0}:3,${A1},${A2}:5:40`;
    const query = `?model=${SEQ_MODEL}&seed=5&seq=${seq}&backend=wasm`;
    const { page, context, logs } = await openApp(browser, server.url, { query });
    try {
      const r = await wholeSequence(page, seq);
      const frames = 56 + 56 + 40 - 2 * 8;
      assert.deepEqual(r.dims, [1, SEQ_META.persons, frames, 25, 3]);
      assert.deepEqual(r.sequence!.steps.map((s) => [s.seed, s.frames, s.pinned]).filter((_, i) => i !== 1), [[3, 56, true], [5, 40, true]]);
      assert.equal(await page.locator('#seq-steps li').count(), 3);
      assert.match(await text(page, '#seq-length'), new RegExp(`3 steps · ${(frames / SEQ_META.fps).toFixed(1)} s`));
      assert.equal(await page.inputValue('#seq-text'), seq);
      // the unpinned step shows the seed the search chose
      assert.equal(await attribute(page, '#seq-steps li:nth-child(2) .seq-seed', 'placeholder'), String(r.sequence!.steps[1].seed));
      assert.equal(await page.isDisabled('#variations'), true);
      const grab = async (selector: string) => {
        const [dl] = await Promise.all([page.waitForEvent('download'), page.click(selector)]);
        const path = resolve(OUT, `download-${dl.suggestedFilename()}`);
        await dl.saveAs(path);
        return { name: dl.suggestedFilename(), bytes: readFileSync(path) };
      };
      const json = await grab('[data-download="json"]');
      assert.match(json.name, new RegExp(`^${SEQ_MODEL}_sequence_.*_seed3\\.json$`));
      const doc = JSON.parse(json.bytes.toString('utf8'));
      assert.equal(doc.frames, frames);
      assert.equal(doc.sequence.text, seq);
      assert.deepEqual(doc.sequence.steps.map((s: { start: number }) => s.start), [0, 48, 96]);
      assert.ok(maxAbsDiff(doc.joints.flat(3), r.joints) <= 1e-6);
      const bvh = (await grab('[data-download="bvh"][data-person="0"]')).bytes.toString('utf8');
      assert.match(bvh, new RegExp(`\\nFrames: ${frames}\\n`));
      const npy = await grab('[data-download="npy"]');
      assert.match(npy.bytes.subarray(10, 90).toString('latin1'), new RegExp(`'shape': \\(${SEQ_META.persons}, ${frames}, 25, 3\\)`));
      await page.screenshot({ path: resolve(OUT, 'e2e-sequence.png') });
      assert.deepEqual(consoleErrors(logs), []);
      // the same link gives the same motion
      await page.reload();
      await page.waitForFunction(() => window.__actformer?.isReady);
      const again = await wholeSequence(page, seq);
      assert.equal(maxAbsDiff(again.joints, r.joints), 0);
    } finally {
      await context.close();
    }
  });

  it('the editor adds, reorders and removes steps, the URL follows; bad text says why and the motion keeps playing', async () => {
    const { page, context } = await openApp(browser, server.url, { query: `?model=${SEQ_MODEL}&action=${A0}&seed=9&backend=wasm` });
    try {
      await page.click('#seq-add');  // the clip on screen becomes step 1
      await wholeSequence(page, `${A0}:9`);
      await page.selectOption('#action', String(1));
      await page.click('#seq-add');
      const two = await wholeSequence(page, `${A0}:9,${A1}`);
      assert.equal(two.dims[2], 56 + 56 - 8);
      assert.match(page.url(), new RegExp(`[?&]seq=${A0}:9,${A1}(&|$)`));
      await page.click('#seq-steps li:nth-child(1) [data-act="down"]');
      await wholeSequence(page, `${A1},${A0}:9`);
      await page.fill('#seq-steps li:nth-child(2) .seq-frames', '30');
      await page.press('#seq-steps li:nth-child(2) .seq-frames', 'Tab');
      const edited = await wholeSequence(page, `${A1},${A0}:9:30`);
      assert.equal(edited.dims[2], 56 + 30 - 8);
      await page.click('#seq-steps li:nth-child(1) [data-act="remove"]');
      const one = await wholeSequence(page, `${A0}:9:30`);
      // bad text: a message naming the step, nothing else changes
      await page.fill('#seq-text', `${A0},no-such-action`);
      await page.press('#seq-text', 'Enter');
      assert.equal(await page.isVisible('#seq-msg'), true);
      assert.match(await text(page, '#seq-msg'), /Step 2 \(“no-such-action”\): unknown action/);
      assert.equal(await page.getAttribute('#seq-text', 'aria-invalid'), 'true');
      assert.equal(maxAbsDiff((await last(page)).joints, one.joints), 0);
      assert.equal((await appState(page)).sequence, `${A0}:9:30`);
      // options: in place keeps the figures' mean root still
      await page.check('#seq-inplace');
      await page.waitForFunction(() => new URL(location.href).searchParams.get('inplace') === '1');
      await page.click('#seq-clear');
      await page.waitForFunction(() => !window.__actformer?.last()?.sequence && !new URL(location.href).searchParams.has('seq'));
      assert.equal((await last(page)).dims[2], SEQ_META.frames);
      assert.equal(await page.locator('#seq-steps li').count(), 0);
    } finally {
      await context.close();
    }
  });

  it('camera: a travelling sequence is followed; view presets look from the front, side and top', async () => {
    const seq = `${A0}:3,${A0},${A0}`;
    const { page, context } = await openApp(browser, server.url, { query: `?model=${SEQ_MODEL}&seed=1&seq=${seq}&backend=wasm` });
    try {
      await wholeSequence(page, seq);
      const camera = () => page.evaluate(() => {
        const r = window.__actformer!.renderer()!;
        const c = r.camera.position, t = r.controls.target;
        return { cam: [c.x, c.y, c.z], target: [t.x, t.y, t.z], follow: r.following, travel: r.travel };
      });
      const start = await camera();
      if (start.travel > 3) assert.equal(start.follow, true, 'a sequence that travels more than 3 m is followed');
      assert.equal(await page.isChecked('#follow'), true, 'the camera follows by default');
      // the camera's target moves with the figures: at the last frame it is by their roots
      await page.click('#play');  // pause
      await page.fill('#scrub', String((await last(page)).dims[2] - 1));
      await page.dispatchEvent('#scrub', 'input');
      const r = await last(page);
      const P = r.dims[1], T = r.dims[2];
      // the view draws a motion about its mean root (over all frames): the last frame's roots from there
      let rx = 0, rz = 0, mx = 0, mz = 0;
      for (let p = 0; p < P; p++) {
        const o = ((p * T + T - 1) * 25) * 3;
        rx += r.joints[o] / P; rz += r.joints[o + 2] / P;
        for (let t = 0; t < T; t++) { mx += r.joints[((p * T + t) * 25) * 3] / (P * T); mz += r.joints[((p * T + t) * 25) * 3 + 2] / (P * T); }
      }
      rx -= mx; rz -= mz;
      // (the view follows on its next frames: a loaded machine draws a few a second)
      await page.waitForFunction(([x, z]) => {
        const t = window.__actformer!.renderer()!.controls.target;
        return Math.hypot(t.x - x, t.z - z) < 0.6;
      }, [rx, rz], { timeout: 15_000 }).catch(() => undefined);
      const end = await camera();
      assert.ok(Math.hypot(end.target[0] - rx, end.target[2] - rz) < 0.6, `target ${end.target} vs figures at ${[rx, rz]}`);
      for (const [preset, check] of [
        ['top', (c: typeof end) => c.cam[1] - c.target[1] > 3 * Math.hypot(c.cam[0] - c.target[0], c.cam[2] - c.target[2])],
        ['front', (c: typeof end) => Math.abs(c.cam[1] - c.target[1]) < 0.2 * Math.hypot(c.cam[0] - c.target[0], c.cam[2] - c.target[2])],
      ] as const) {
        await page.selectOption('#view-preset', preset);
        await page.waitForTimeout(200);
        assert.ok(check(await camera()), `${preset} view: ${JSON.stringify(await camera())}`);
      }
      await page.screenshot({ path: resolve(OUT, 'e2e-sequence-front.png') });
    } finally {
      await context.close();
    }
  });

  it('a sequence in the link that cannot be read gives a notice and a single clip', async () => {
    const { page, context } = await openApp(browser, server.url, { query: `?model=${SEQ_MODEL}&seed=2&seq=${A0}:1,,${A1}&backend=wasm` });
    try {
      assert.match(await text(page, '#notices'), /The sequence in the link could not be read — Step 2 .*action is missing.*single clip/);
      const r = await last(page);
      assert.equal(r.sequence, undefined);
      assert.equal(r.dims[2], SEQ_META.frames);
    } finally {
      await context.close();
    }
  });
});

describe('JavaScript runtime alone (?backend=js)', () => {
  it('generates two-person variations without fetching onnxruntime at all', async () => {
    const { page, context, logs } = await openApp(browser, server.url, { query: '?model=cmu-2p&seed=3&n=2&backend=js' });
    try {
      const r = await last(page);
      assert.equal(r.backend, 'js');
      assert.deepEqual(r.dims.slice(0, 2), [2, 2]);
      assert.ok(r.joints.every(Number.isFinite));
      assert.equal(await text(page, '#status-backend'), 'JS');
      await page.waitForTimeout(1500);   // no hand-over in a manual choice
      assert.equal((await appState(page)).backendInUse, 'js');
      const ortFiles = await page.evaluate(() => performance.getEntriesByType('resource').map((e) => e.name).filter((n) => /\/ort[.-]/.test(n)));
      assert.deepEqual(ortFiles, []);
      assert.deepEqual(consoleErrors(logs), []);
    } finally {
      await context.close();
    }
  });
});

describe('without WebGL', () => {
  it('says so in the page, and still generates and offers downloads', async () => {
    const noGl = await launchBrowser({ extraArgs: ['--disable-webgl', '--disable-3d-apis'] });
    try {
      const { page, context } = await openApp(noGl, server.url, { query: `?model=${MODEL}&backend=wasm` });
      assert.equal(await page.isVisible('#nowebgl'), true);
      assert.match(await text(page, '#nowebgl'), /WebGL/);
      assert.notEqual(await last(page), null);
      assert.equal(await page.isEnabled('[data-download="json"]'), true);
      await page.screenshot({ path: resolve(OUT, 'e2e-nowebgl.png') });
      await context.close();
    } finally {
      await noGl.close();
    }
  });
});

describe('WebGPU (headless Chromium with --enable-unsafe-webgpu)', () => {
  let gpuBrowser: Browser | undefined;
  before(async () => { gpuBrowser = await launchBrowser({ webgpu: true }); });
  after(async () => { await gpuBrowser?.close(); });

  it('automatic backend: first motion from the JavaScript runtime, then WASM with the same joints; a software adapter is skipped', async () => {
    const { page, context, logs } = await openApp(gpuBrowser!, server.url, { query: `?model=${MODEL}&seed=8` });
    try {
      const first = await last(page);
      assert.equal(first.backend, 'js', 'the first motion must not wait for onnxruntime');
      // no onnxruntime file is fetched before the first motion is on screen
      const beforeFirst = await page.evaluate(() => {
        const at = window.__actformer!.firstMotionMs()!;
        return performance.getEntriesByType('resource').filter((r) => /ort[.-]/.test(r.name) && r.startTime < at).map((r) => r.name);
      });
      assert.deepEqual(beforeFirst, []);
      await page.waitForFunction(() => window.__actformer!.events.some((e) => e.kind === 'backend-trial'), null, { timeout: 60_000 });
      const upgrade = await page.evaluate(() => window.__actformer!.events.find((e) => e.kind === 'runtime')?.text ?? '');
      assert.match(upgrade, /WASM: faster than the JavaScript runtime .* same joints/, logs.join('\n'));
      // the same action and seed on WASM: the joints the JavaScript runtime drew, within 1e-4 m
      await page.evaluate(() => window.__actformer!.generate({}));
      const again = await last(page);
      assert.equal(again.backend, 'wasm');
      const diff = again.joints.reduce((m, v, i) => Math.max(m, Math.abs(v - first.joints[i])), 0);
      assert.ok(diff <= 1e-4, `JavaScript runtime and WASM differ by ${diff} m`);
      const trial = await page.evaluate(() => window.__actformer!.events.find((e) => e.kind === 'backend-trial')!.text);
      const adapter = await page.evaluate(async () => {
        const gpu = (navigator as Navigator & { gpu?: { requestAdapter(): Promise<{ info?: { description?: string; architecture?: string } } | null> } }).gpu;
        const a = await gpu?.requestAdapter();
        return a ? `${a.info?.architecture ?? ''} ${a.info?.description ?? ''}` : 'none';
      });
      // SwiftShader here: skipped as software. On a machine with a real GPU the trial times both.
      if (/swiftshader/i.test(adapter)) assert.match(trial, /software WebGPU adapter .* skipped/);
      assert.equal((await appState(page)).backendInUse, /swiftshader/i.test(adapter) ? 'wasm' : (await appState(page)).backendInUse);
      assert.match(await page.getAttribute('#status-backend', 'title') ?? '', /JavaScript runtime|measured|skipped|WebGPU/);
      assert.match(await page.evaluate(() => document.querySelector<HTMLSelectElement>('#backend')!.options[0].text), /measured/);
    } finally {
      await context.close();
    }
  });

  it('generates on WebGPU and matches WASM (B = 1)', async (t) => {
    const q = `?model=${MODEL}&action=${encodeURIComponent(ACTION.name)}&seed=2024&fp16=0`;
    const { page, context, logs } = await openApp(gpuBrowser!, server.url, { query: `${q}&backend=webgpu`, timeout: 240_000 });
    try {
      const st = await appState(page);
      if (st.backendInUse !== 'webgpu') {
        const why = (await page.evaluate(() => window.__actformer!.events.filter((e) => e.kind === 'backend').map((e) => e.text))).join('; ');
        const msg = `WebGPU is NOT available in this headless Chromium (${why || 'no reason logged'}); the WebGPU check did not run.`;
        console.warn(`\n*** ${msg}\n`);
        if (process.env.E2E_REQUIRE_WEBGPU === '1') assert.fail(msg);
        t.skip(msg);
        return;
      }
      assert.match(await text(page, '#status-backend'), /WebGPU/);
      const gpu = await last(page);
      assert.equal(gpu.backend, 'webgpu');
      await page.locator('#view').screenshot({ path: resolve(OUT, 'e2e-webgpu-canvas.png') });
      await page.evaluate(() => window.__actformer!.setBackend('wasm'));
      await page.evaluate(() => window.__actformer!.generate());
      const cpu = await last(page);
      assert.equal(cpu.backend, 'wasm');
      const diff = maxAbsDiff(gpu.joints, cpu.joints);
      console.log(`WebGPU vs WASM max |Δ| = ${diff.toExponential(2)} m (WebGPU run ${gpu.runMs.toFixed(1)} ms, WASM ${cpu.runMs.toFixed(1)} ms)`);
      assert.ok(diff <= 1e-3, `WebGPU and WASM joints differ by ${diff} m\n${logs.join('\n')}`);
      assert.deepEqual(consoleErrors(logs), [], 'onnxruntime and the page must not print errors on WebGPU either');

      // A lost WebGPU device: the next generation runs on WASM and the page says so.
      await page.evaluate(() => window.__actformer!.setBackend('webgpu'));
      assert.equal((await appState(page)).backendInUse, 'webgpu');
      assert.equal(await page.evaluate(() => window.__actformer!.loseWebGpuDevice()), true);
      await page.evaluate(() => window.__actformer!.generate({ seed: 2025 }));
      const after = await last(page);
      assert.equal(after.backend, 'wasm');
      assert.match((await page.locator('.notice').allTextContents()).join('\n'), /WebAssembly|WASM/);
      assert.match(await text(page, '#status-backend'), /WASM/);
      await page.screenshot({ path: resolve(OUT, 'e2e-webgpu-lost.png') });
    } finally {
      await context.close();
    }
  });
});
