/**
 * The metadata contract in the browser: export/actformer/model_meta.schema.json is the one
 * definition of `<id>.json` (export.py validates what it writes against it with
 * actformer/contract.py); this validator covers the JSON Schema keywords that file uses.
 */
import schemaJson from '../export/actformer/model_meta.schema.json';

export interface SchemaNode {
  $ref?: string;
  type?: 'object' | 'array' | 'string' | 'boolean' | 'integer' | 'number';
  enum?: unknown[];
  minimum?: number;
  maximum?: number;
  pattern?: string;
  minItems?: number;
  maxItems?: number;
  items?: SchemaNode;
  required?: string[];
  properties?: Record<string, SchemaNode>;
  $defs?: Record<string, SchemaNode>;
  [key: string]: unknown;
}

export const META_SCHEMA = schemaJson as unknown as SchemaNode;

const isType: Record<NonNullable<SchemaNode['type']>, (v: unknown) => boolean> = {
  object: (v) => typeof v === 'object' && v !== null && !Array.isArray(v),
  array: (v) => Array.isArray(v),
  string: (v) => typeof v === 'string',
  boolean: (v) => typeof v === 'boolean',
  integer: (v) => Number.isInteger(v),
  number: (v) => typeof v === 'number' && Number.isFinite(v),
};

const kind = (v: unknown) => (v === null ? 'null' : Array.isArray(v) ? 'array' : typeof v);

/** Every way `value` breaks `schema`, as 'path: what' strings (empty when it conforms). */
export function schemaErrors(value: unknown, schema: SchemaNode, root: SchemaNode = schema, path = '$'): string[] {
  if (schema.$ref) {
    let node: unknown = root;
    for (const part of schema.$ref.replace(/^#\//, '').split('/')) node = (node as Record<string, unknown>)[part];
    return schemaErrors(value, node as SchemaNode, root, path);
  }
  if (schema.type && !isType[schema.type](value)) return [`${path}: must be of type ${schema.type}, got ${kind(value)}`];
  const errors: string[] = [];
  if (schema.enum && !schema.enum.includes(value)) errors.push(`${path}: must be one of ${JSON.stringify(schema.enum)}, got ${JSON.stringify(value)}`);
  if (typeof value === 'number') {
    if (schema.minimum !== undefined && value < schema.minimum) errors.push(`${path}: must be >= ${schema.minimum}, got ${value}`);
    if (schema.maximum !== undefined && value > schema.maximum) errors.push(`${path}: must be <= ${schema.maximum}, got ${value}`);
  }
  if (typeof value === 'string' && schema.pattern && !new RegExp(schema.pattern).test(value)) {
    errors.push(`${path}: ${JSON.stringify(value)} does not match ${schema.pattern}`);
  }
  if (Array.isArray(value)) {
    if (value.length < (schema.minItems ?? 0)) errors.push(`${path}: needs at least ${schema.minItems} items, has ${value.length}`);
    if (schema.maxItems !== undefined && value.length > schema.maxItems) errors.push(`${path}: allows at most ${schema.maxItems} items, has ${value.length}`);
    if (schema.items) value.forEach((item, i) => { errors.push(...schemaErrors(item, schema.items!, root, `${path}[${i}]`)); });
  }
  if (isType.object(value)) {
    const obj = value as Record<string, unknown>;
    for (const k of schema.required ?? []) if (!(k in obj)) errors.push(`${path}: missing required key "${k}"`);
    for (const [k, sub] of Object.entries(schema.properties ?? {})) {
      if (k in obj) errors.push(...schemaErrors(obj[k], sub, root, `${path}.${k}`));
    }
  }
  return errors;
}

/** Violations of the metadata contract: the schema, plus what it cannot state (as contract.py). */
export function metaErrors(meta: unknown): string[] {
  const errors = schemaErrors(meta, META_SCHEMA);
  if (errors.length) return errors;
  const m = meta as { joints: { index: number }[]; classes: { index: number }[]; limb_lengths: number[] };
  if (m.limb_lengths.length !== m.joints.length) {
    errors.push(`$.limb_lengths: one entry per joint (${m.joints.length}), got ${m.limb_lengths.length}`);
  }
  for (const key of ['joints', 'classes'] as const) {
    if (m[key].some((e, i) => e.index !== i)) errors.push(`$.${key}: indices must be 0..${m[key].length - 1} in order`);
  }
  return errors;
}
