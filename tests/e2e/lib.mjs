/**
 * Shared helpers for the browser tests and the bench: start/stop `vite preview` on a loopback port,
 * launch the system Chromium (headless, optionally with WebGPU) through playwright-core.
 */
import { existsSync, mkdirSync } from 'node:fs';
import { resolve, dirname } from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';
import { preview } from 'vite';

export const ROOT = resolve(dirname(fileURLToPath(import.meta.url)), '../..');
export const RESULTS = resolve(ROOT, 'test-results');

/** Chromium binary: $CHROMIUM_PATH, else the Debian/Ubuntu locations. */
export function chromiumPath() {
  const candidates = [process.env.CHROMIUM_PATH, '/usr/bin/chromium', '/usr/bin/chromium-browser', '/usr/bin/google-chrome'];
  const found = candidates.find((p) => p && existsSync(p));
  if (!found) throw new Error('No Chromium found: install it (apt-get install chromium) or set CHROMIUM_PATH.');
  return found;
}

/** Serve dist/ with `vite preview` on 127.0.0.1 (free port). Returns { url, close }. */
export async function startPreview() {
  if (!existsSync(resolve(ROOT, 'dist/index.html'))) throw new Error('dist/ is missing: run `npm run build` first.');
  const server = await preview({
    root: ROOT,
    configFile: resolve(ROOT, 'vite.config.ts'),
    logLevel: 'warn',
    preview: { host: '127.0.0.1', port: 0, strictPort: false, open: false },
  });
  const addr = server.httpServer.address();
  const url = `http://127.0.0.1:${addr.port}/`;
  return {
    url,
    close: () => new Promise((res) => { server.httpServer.close(() => res()); server.httpServer.closeAllConnections?.(); }),
  };
}

/** Launch headless Chromium; `webgpu: true` adds --enable-unsafe-webgpu (SwiftShader without a GPU). */
export async function launchBrowser({ webgpu = false, extraArgs = [] } = {}) {
  const args = [
    '--no-sandbox', '--disable-background-networking', '--disable-component-update', '--disable-sync',
    '--no-first-run', '--disable-dev-shm-usage', '--use-angle=swiftshader', '--enable-unsafe-swiftshader',
  ];
  if (webgpu) args.push('--enable-unsafe-webgpu', '--enable-features=Vulkan', '--use-webgpu-adapter=swiftshader');
  args.push(...extraArgs);
  return chromium.launch({ executablePath: chromiumPath(), headless: true, args });
}

export function resultsDir() {
  mkdirSync(RESULTS, { recursive: true });
  return RESULTS;
}

/** Open the app and wait until it is ready (a motion generated, or an error shown). */
export async function openApp(browser, url, { query = '', timeout = 90_000, viewport = { width: 1280, height: 800 } } = {}) {
  const context = await browser.newContext({ viewport, acceptDownloads: true });
  const page = await context.newPage();
  const logs = [];
  page.on('console', (m) => logs.push(`[${m.type()}] ${m.text()}`));
  page.on('pageerror', (e) => logs.push(`[pageerror] ${e.message}`));
  await page.goto(url + query);
  await page.waitForFunction(() => window.__actformer && (window.__actformer.isReady || window.__actformer.state().error), null, { timeout });
  return { context, page, logs };
}
