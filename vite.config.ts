import { defineConfig } from 'vite';

// Static site, relative base: works from any sub-path (GitHub Pages project sites, file servers).
// ACTFORMER_PUBLIC_DIR lets development point at another folder of models (default public/).
export default defineConfig({
  base: './',
  publicDir: process.env.ACTFORMER_PUBLIC_DIR || 'public',
  // onnxruntime-web finds its .wasm via import.meta.url; pre-bundling would break that in dev.
  optimizeDeps: { exclude: ['onnxruntime-web'] },
  build: {
    target: 'es2022',
    outDir: 'dist',
    // The ORT bundles are ~400 kB minified; they load on demand in their own chunks.
    chunkSizeWarningLimit: 800,
  },
  server: { host: '127.0.0.1', port: 5173 },
  preview: { host: '127.0.0.1', port: 4173 },
});
