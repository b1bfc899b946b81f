import { createReadStream, existsSync, readFileSync, statSync } from 'node:fs';
import { resolve, sep } from 'node:path';
import { defineConfig, type Plugin } from 'vite';

/**
 * `vite preview` gzips every response on the fly, .wasm included: ~1 s of CPU per 30 MB request.
 * On loopback the bytes are free, so serve the ORT .wasm files and the .onnx models as they are
 * (static hosts such as GitHub Pages compress and cache them themselves).
 */
function previewBinariesAsIs(): Plugin {
  return {
    name: 'actformer:preview-binaries-as-is',
    configurePreviewServer(server) {
      const dist = resolve(server.config.root, server.config.build.outDir);
      server.middlewares.use((req, res, next) => {
        const path = decodeURIComponent((req.url ?? '').split('?')[0]);
        const type = path.endsWith('.wasm') ? 'application/wasm' : path.endsWith('.onnx') ? 'application/octet-stream' : null;
        if (!type) return next();
        const file = resolve(dist, `.${path}`);
        if (!file.startsWith(dist + sep) || !existsSync(file)) return next();
        res.setHeader('Content-Type', type);
        res.setHeader('Content-Length', String(statSync(file).size));
        res.setHeader('Cache-Control', 'no-cache');
        createReadStream(file).pipe(res);
      });
    },
  };
}

/**
 * Preload what the first motion waits for, from the page's <head>: the model manifest and every
 * listed model's metadata (small JSON files the catalogue reads before anything else). The
 * onnxruntime WASM (11 MB) is no longer among them: automatic mode draws the first motion with
 * the JavaScript runtime (src/onnx-js.ts) and fetches onnxruntime after it.
 */
function preloadFirstMotion(): Plugin {
  return {
    name: 'actformer:preload-first-motion',
    apply: 'build',
    transformIndexHtml: {
      order: 'post',
      handler(_html, ctx) {
        const publicDir = ctx.server?.config.publicDir ?? resolve(process.env.ACTFORMER_PUBLIC_DIR || 'public');
        const manifest = resolve(publicDir, 'models/manifest.json');
        const ids: string[] = existsSync(manifest) ? (JSON.parse(readFileSync(manifest, 'utf8')).models ?? []) : [];
        const link = (href: string) => ({ tag: 'link', attrs: { rel: 'preload', href, as: 'fetch', crossorigin: 'anonymous' }, injectTo: 'head-prepend' as const });
        // The model file itself: which one depends on ?model= and ?fp16=, so a few lines in the head
        // pick it (the default is the manifest's first) and start its download while the page's
        // script is still arriving; the page's own fetch of it is then served from that preload.
        const files: Record<string, [string, string]> = {};
        for (const id of ids) {
          const metaPath = resolve(publicDir, 'models', `${id}.json`);
          if (!existsSync(metaPath)) continue;
          const meta = JSON.parse(readFileSync(metaPath, 'utf8'));
          files[id] = [meta.onnx_fp16?.file ?? meta.onnx.file, meta.onnx.file];
        }
        const pick = `(function(){var f=${JSON.stringify(files)},q=new URLSearchParams(location.search),m=f[q.get('model')]||f[${JSON.stringify(ids[0] ?? '')}];`
          + `if(!m||q.get('backend')==='webgpu')return;var l=document.createElement('link');l.rel='preload';l.as='fetch';l.crossOrigin='anonymous';`
          + `l.href='./models/'+encodeURIComponent(q.get('fp16')==='0'?m[1]:m[0]);document.head.appendChild(l)})()`;
        return [
          link('./models/manifest.json'),
          ...ids.map((id) => link(`./models/${encodeURIComponent(id)}.json`)),
          { tag: 'script', children: pick, injectTo: 'head-prepend' as const },
        ];
      },
    },
  };
}

// Static site, relative base: works from any sub-path (GitHub Pages project sites, file servers).
// ACTFORMER_PUBLIC_DIR lets development point at another folder of models (default public/).
export default defineConfig({
  base: './',
  publicDir: process.env.ACTFORMER_PUBLIC_DIR || 'public',
  plugins: [previewBinariesAsIs(), preloadFirstMotion()],
  // onnxruntime-web finds its .wasm via import.meta.url; pre-bundling would break that in dev.
  optimizeDeps: { exclude: ['onnxruntime-web'] },
  build: {
    target: 'es2022',
    outDir: 'dist',
    // three.js makes the main chunk ~600 kB; the ORT bundles load on demand in their own chunks.
    chunkSizeWarningLimit: 800,
  },
  server: { host: '127.0.0.1', port: 5173 },
  preview: { host: '127.0.0.1', port: 4173 },
});
