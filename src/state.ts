/**
 * The app's shareable state in the URL (?model=…&action=…&seed=…&n=…&backend=…, and for a
 * sequence &seq=walk:7,bye,bow&sloop=1&inplace=1&feet=1), and how
 * unknown or malformed values fall back to defaults with a notice. Framework-free.
 */
import type { BackendChoice, ClassMeta } from './model';
import { parseSeed } from './noise';
import { DEFAULT_SEQUENCE_OPTIONS, formatSequence, parseSequence, SequenceError } from './sequence';

export const MAX_VARIATIONS = 8;

export interface AppState {
  model: string;
  /** Class index. */
  action: number;
  seed: number;
  /** Samples side by side (1 = single). */
  variations: number;
  backend: BackendChoice;
  fp16: boolean;
  /** A sequence in its text form (docs/contract.md), '' for a single clip; seed is its seed S. */
  sequence: string;
  /** Sequence options: seamless loop, horizontal travel removed, foot contact cleanup. */
  seqLoop: boolean;
  seqInPlace: boolean;
  seqFeet: boolean;
}

export interface RawParams {
  model?: string;
  action?: string;
  seed?: string;
  n?: string;
  backend?: string;
  fp16?: string;
  seq?: string;
  sloop?: string;
  inplace?: string;
  feet?: string;
}

export function readParams(search: string): RawParams {
  const q = new URLSearchParams(search);
  const get = (k: string) => (q.has(k) ? (q.get(k) ?? '') : undefined);
  return {
    model: get('model'), action: get('action'), seed: get('seed'), n: get('n'), backend: get('backend'), fp16: get('fp16'),
    seq: get('seq'), sloop: get('sloop'), inplace: get('inplace'), feet: get('feet'),
  };
}

export interface Resolved<T> { value: T; notice?: string }

export function resolveModel(raw: string | undefined, available: string[], fallback: string): Resolved<string> {
  if (raw === undefined || raw === '') return { value: fallback };
  if (available.includes(raw)) return { value: raw };
  return { value: fallback, notice: `Model “${clip(raw)}” is not offered here; showing “${fallback}” instead.` };
}

/** Accepts a class name (as in the metadata), a label, or an index. */
export function resolveAction(raw: string | undefined, classes: ClassMeta[], fallback = 0): Resolved<number> {
  if (raw === undefined || raw === '') return { value: fallback };
  const byName = classes.find((c) => c.name === raw) ?? classes.find((c) => c.name.toLowerCase() === raw.toLowerCase())
    ?? classes.find((c) => c.label.toLowerCase() === raw.toLowerCase());
  if (byName) return { value: byName.index };
  if (/^\d+$/.test(raw)) {
    const i = Number(raw);
    if (i < classes.length) return { value: i };
  }
  const fb = classes[fallback];
  return { value: fallback, notice: `Action “${clip(raw)}” is not in this model; showing “${fb?.label ?? fallback}” instead.` };
}

export function resolveSeed(raw: string | undefined, fallback: () => number): Resolved<number> {
  if (raw === undefined || raw === '') return { value: fallback() };
  const r = parseSeed(raw);
  if (!r.ok) {
    const v = fallback();
    return { value: v, notice: `${r.message} Using seed ${v} instead.` };
  }
  return { value: r.seed, notice: r.reduced ? r.message : undefined };
}

export function resolveVariations(raw: string | undefined): Resolved<number> {
  if (raw === undefined || raw === '') return { value: 1 };
  const n = Number(raw);
  if (Number.isInteger(n) && n >= 1 && n <= MAX_VARIATIONS) return { value: n };
  const v = Number.isFinite(n) ? Math.max(1, Math.min(MAX_VARIATIONS, Math.round(n))) : 1;
  return { value: v, notice: `Variations must be 1 to ${MAX_VARIATIONS}; showing ${v}.` };
}

export function resolveBackend(raw: string | undefined): Resolved<BackendChoice> {
  if (raw === undefined || raw === '' || raw === 'auto') return { value: 'auto' };
  if (raw === 'webgpu' || raw === 'wasm' || raw === 'js') return { value: raw };
  return { value: 'auto', notice: `Backend “${clip(raw)}” is unknown; using automatic selection.` };
}

/** A sequence from the URL, as canonical text ('' when absent or unreadable, with a notice). */
export function resolveSequence(raw: string | undefined, classes: ClassMeta[], frames: number): Resolved<string> {
  if (raw === undefined || raw.trim() === '') return { value: '' };
  try {
    return { value: formatSequence(parseSequence(raw, classes, frames, DEFAULT_SEQUENCE_OPTIONS.blend), classes) };
  } catch (e) {
    const why = e instanceof SequenceError ? e.message : String(e);
    return { value: '', notice: `The sequence in the link could not be read — ${why} Showing a single clip instead.` };
  }
}

/** Query string for a state (action as its class name; defaults omitted). */
export function writeParams(s: AppState, classes: ClassMeta[]): string {
  const q = new URLSearchParams();
  q.set('model', s.model);
  const c = classes[s.action];
  const nameIsUnique = c && classes.filter((k) => k.name === c.name).length === 1 && !/^\d+$/.test(c.name);
  q.set('action', nameIsUnique ? c.name : String(s.action));
  q.set('seed', String(s.seed));
  if (s.variations > 1) q.set('n', String(s.variations));
  if (s.backend !== 'auto') q.set('backend', s.backend);
  if (!s.fp16) q.set('fp16', '0');
  if (s.sequence) {
    q.set('seq', s.sequence);
    if (s.seqLoop) q.set('sloop', '1');
    if (s.seqInPlace) q.set('inplace', '1');
    if (s.seqFeet) q.set('feet', '1');
  }
  // ':' and ',' are legal in a query: keep the sequence readable in the address bar
  return `?${q.toString().replace(/%3A/gi, ':').replace(/%2C/gi, ',')}`;
}

function clip(s: string, n = 40): string {
  return s.length > n ? `${s.slice(0, n)}…` : s;
}
