import { defineConfig } from 'vitest/config';

// `npm test`: library tests in Node; models run on onnxruntime-web's WASM backend (one thread).
export default defineConfig({
  test: {
    include: ['tests/web/**/*.test.ts'],
    environment: 'node',
    testTimeout: 120_000,
    hookTimeout: 120_000,
    // The CPU is small and each file loads WASM sessions: keep files in one fork, sequential.
    pool: 'forks',
    fileParallelism: false,
  },
});
