/**
 * Shared helpers for the browser tests and the bench: start/stop `vite preview` on a loopback port,
 * launch the system Chromium (headless, optionally with WebGPU) through playwright-core.
 */
import { createReadStream, existsSync, mkdirSync, statSync } from 'node:fs';
import { createServer } from 'node:http';
import type { AddressInfo } from 'node:net';
import { resolve, dirname } from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium, type Browser, type BrowserContext, type BrowserContextOptions, type Page } from 'playwright-core';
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
  const addr = server.httpServer.address() as AddressInfo;
  const url = `http://127.0.0.1:${addr.port}/`;
  return {
    url,
    close: () => new Promise<void>((res) => {
      server.httpServer.close(() => res());
      (server.httpServer as { closeAllConnections?: () => void }).closeAllConnections?.();
    }),
  };
}

const TYPES: Record<string, string> = { '.html': 'text/html', '.js': 'text/javascript', '.css': 'text/css', '.json': 'application/json', '.wasm': 'application/wasm', '.onnx': 'application/octet-stream' };

/**
 * A bare static file server for dist/ mounted under a sub-path (like a GitHub Pages project site),
 * to check that the build works from any sub-path. Returns { url, close }.
 */
export async function startSubpathServer(prefix = '/some/sub/path/') {
  const dist = resolve(ROOT, 'dist');
  const server = createServer((req, res) => {
    const path = decodeURIComponent((req.url ?? '/').split('?')[0]);
    if (!path.startsWith(prefix)) { res.writeHead(404).end('outside the site'); return; }
    let file = resolve(dist, `./${path.slice(prefix.length)}`);
    if (!file.startsWith(dist)) { res.writeHead(403).end(); return; }
    if (existsSync(file) && statSync(file).isDirectory()) file = resolve(file, 'index.html');
    if (!existsSync(file)) { res.writeHead(404).end('not found'); return; }
    const ext = file.slice(file.lastIndexOf('.'));
    res.writeHead(200, { 'Content-Type': TYPES[ext] ?? 'application/octet-stream', 'Content-Length': statSync(file).size });
    createReadStream(file).pipe(res);
  });
  await new Promise<void>((r) => server.listen(0, '127.0.0.1', () => r()));
  return {
    url: `http://127.0.0.1:${(server.address() as AddressInfo).port}${prefix}`,
    close: () => new Promise<void>((r) => { server.close(() => r()); server.closeAllConnections?.(); }),
  };
}

/** Launch headless Chromium; `webgpu: true` adds --enable-unsafe-webgpu (SwiftShader without a GPU). */
export async function launchBrowser({ webgpu = false, extraArgs = [] as string[] } = {}): Promise<Browser> {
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

/**
 * A browser context whose pages install the app's test hook (window.__actformer): the page
 * exposes it only when this flag is set before its scripts run, never in production use.
 */
export async function newAppContext(browser: Browser, options: BrowserContextOptions = {}): Promise<BrowserContext> {
  const context = await browser.newContext(options);
  await context.addInitScript(() => { window.__actformerTestHook = true; });
  return context;
}

/** Open the app and wait until it is ready (a motion generated, or an error shown). */
export interface OpenedApp { context: BrowserContext; page: Page; logs: string[]; external: string[] }

export async function openApp(browser: Browser, url: string, { query = '', timeout = 90_000, viewport = { width: 1280, height: 800 } } = {}): Promise<OpenedApp> {
  const context = await newAppContext(browser, { viewport, acceptDownloads: true });
  const page = await context.newPage();
  const logs: string[] = [];
  const external: string[] = [];
  page.on('request', (r) => {
    const u = r.url();
    if (!/^(data:|blob:|http:\/\/127\.0\.0\.1[:/])/.test(u)) external.push(u);
  });
  page.on('console', (m) => logs.push(`[${m.type()}] ${m.text()}`));
  page.on('pageerror', (e) => logs.push(`[pageerror] ${e.message}`));
  await page.goto(url + query);
  await page.waitForFunction(() => window.__actformer && (window.__actformer!.isReady || window.__actformer!.state().error), null, { timeout });
  return { context, page, logs, external };
}
