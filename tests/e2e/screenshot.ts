/** Screenshot of the built app: `npx tsx tests/e2e/screenshot.ts [query] [out.png] [--webgpu]`. */
import { resolve } from 'node:path';
import { launchBrowser, openApp, resultsDir, startPreview } from './lib';

const args = process.argv.slice(2);
const webgpu = args.includes('--webgpu');
const [query = '', out = 'app.png'] = args.filter((a) => !a.startsWith('--'));
const server = await startPreview();
const browser = await launchBrowser({ webgpu });
try {
  const { page, logs } = await openApp(browser, server.url, { query });
  await page.waitForTimeout(1200);
  const file = resolve(resultsDir(), out);
  await page.screenshot({ path: file });
  const st = await page.evaluate(() => ({ state: window.__actformer!.state(), events: window.__actformer!.events }));
  console.log(JSON.stringify(st, null, 1));
  console.log(logs.join('\n'));
  console.log('screenshot:', file);
} finally {
  await browser.close();
  await server.close();
}
