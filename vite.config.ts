import { createReadStream, existsSync, statSync } from 'node:fs';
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
 * Preload what the first motion waits for, from the page's <head>: the WASM runtime (15 MB, its
 * compile is the longest step before the first motion), its JS glue and the model manifest. Without
 * this the .wasm request left only after the main script had run and imported the runtime
 * (~0.4-0.7 s after navigation on this machine); 7 interleaved cold loads, first motion median
 * 2.91 s -> 2.65 s (starting the runtime's initialisation later as well measured worse).
 * Automatic mode starts on WASM, so this is the build the page uses first (an explicit
 * ?backend=webgpu fetches the WebGPU build instead).
 */
function preloadRuntime(): Plugin {
  return {
    name: 'actformer:preload-runtime',
    apply: 'build',
    transformIndexHtml: {
      order: 'post',
      handler(_html, ctx) {
        const files = Object.keys(ctx.bundle ?? {});
        const wasm = files.find((f) => /ort-wasm-simd-threaded-[\w-]+\.wasm$/.test(f) && !f.includes('jsep'));
        const glue = files.find((f) => /ort\.wasm\.bundle\.min-[\w-]+\.js$/.test(f));
        if (!wasm || !glue) throw new Error(`preload-runtime: the WASM runtime is not in the bundle (${files.join(', ')})`);
        return [
          { tag: 'link', attrs: { rel: 'preload', href: `./${wasm}`, as: 'fetch', type: 'application/wasm', crossorigin: 'anonymous' }, injectTo: 'head-prepend' },
          { tag: 'link', attrs: { rel: 'modulepreload', href: `./${glue}` }, injectTo: 'head-prepend' },
          { tag: 'link', attrs: { rel: 'preload', href: './models/manifest.json', as: 'fetch', crossorigin: 'anonymous' }, injectTo: 'head-prepend' },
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
  plugins: [previewBinariesAsIs(), preloadRuntime()],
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
