/** Shared helpers for the vitest suites: where models and fixtures live, reading them from disk. */
import { existsSync, readFileSync, readdirSync } from 'node:fs';
import { resolve, dirname } from 'node:path';
import { fileURLToPath } from 'node:url';
import type { ModelMeta } from '../../src/model';

const ROOT = resolve(dirname(fileURLToPath(import.meta.url)), '../..');
/** Directory holding manifest.json, <id>.json and <id>.onnx (override: ACTFORMER_MODELS_DIR). */
export const MODELS_DIR = resolve(ROOT, process.env.ACTFORMER_MODELS_DIR ?? 'public/models');
/** Directory holding <id>-golden.json and noise-golden.json (override: ACTFORMER_FIXTURES_DIR). */
export const FIXTURES_DIR = resolve(ROOT, process.env.ACTFORMER_FIXTURES_DIR ?? 'tests/fixtures');

export function manifestIds(): string[] {
  const path = resolve(MODELS_DIR, 'manifest.json');
  if (!existsSync(path)) return [];
  const m = JSON.parse(readFileSync(path, 'utf8')) as { models: string[] };
  return m.models;
}

/** Ids in the manifest whose metadata and ONNX file are both present on disk. */
export function availableModelIds(): string[] {
  return manifestIds().filter((id) => {
    const metaPath = resolve(MODELS_DIR, `${id}.json`);
    if (!existsSync(metaPath)) return false;
    const meta = readMeta(id);
    return existsSync(resolve(MODELS_DIR, meta.onnx.file));
  });
}

export function readMeta(id: string): ModelMeta {
  return JSON.parse(readFileSync(resolve(MODELS_DIR, `${id}.json`), 'utf8')) as ModelMeta;
}

export function goldenFixtures(): { id: string; path: string }[] {
  if (!existsSync(FIXTURES_DIR)) return [];
  return readdirSync(FIXTURES_DIR)
    .filter((f) => f.endsWith('-golden.json') && f !== 'noise-golden.json' && !f.endsWith('-sequence-golden.json'))
    .map((f) => ({ id: f.slice(0, -'-golden.json'.length), path: resolve(FIXTURES_DIR, f) }));
}

/** `<id>-sequence-golden.json` files (sequences composed by Python from the ONNX model). */
export function sequenceFixtures(): { id: string; path: string }[] {
  if (!existsSync(FIXTURES_DIR)) return [];
  return readdirSync(FIXTURES_DIR)
    .filter((f) => f.endsWith('-sequence-golden.json'))
    .map((f) => ({ id: f.slice(0, -'-sequence-golden.json'.length), path: resolve(FIXTURES_DIR, f) }));
}

/** A fetch() that serves files from MODELS_DIR for any URL under `base` (Node's fetch has no file://). */
export function diskFetch(base = 'http://models.test/'): { base: string; fetch: typeof fetch } {
  const f = async (input: RequestInfo | URL): Promise<Response> => {
    const url = new URL(typeof input === 'string' || input instanceof URL ? input : input.url);
    const rel = decodeURIComponent(url.pathname.replace(/^\//, ''));
    const path = resolve(MODELS_DIR, rel);
    if (!path.startsWith(MODELS_DIR) || !existsSync(path)) return new Response('not found', { status: 404 });
    const body = readFileSync(path);
    return new Response(body, { status: 200, headers: { 'content-length': String(body.byteLength) } });
  };
  return { base, fetch: f as typeof fetch };
}

export async function loadOrtWeb() {
  const ort = await import('onnxruntime-web');
  ort.env.wasm.numThreads = 1;
  ort.env.logLevel = 'error';
  return ort;
}
