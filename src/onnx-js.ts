/**
 * A small ONNX interpreter in plain TypeScript: enough operators to run the exported ActFormer
 * generators (fp32 and fp16 files) without downloading or compiling onnxruntime's 11–15 MB WASM
 * build. The page computes its first motion with it while onnxruntime loads in the background
 * (src/model.ts, backend 'js'), and it is the fallback where WebAssembly is unavailable.
 *
 * Scope: one graph, opset ≥ 13 semantics, float32 compute (fp16 weights are widened when the
 * graph casts them), int64 for shapes and indices. Anything else is a clear OnnxJsError naming
 * the node, never a silent wrong answer. Checked against onnxruntime and the Python golden
 * fixtures in tests/web/onnx-js.test.ts.
 */

export class OnnxJsError extends Error {
  constructor(message: string) {
    super(message);
    this.name = 'OnnxJsError';
  }
}

// ---- Tensors --------------------------------------------------------------------------------

export type DType = 'float32' | 'float16' | 'int64' | 'bool';
/** int64 values are held as doubles (exact to 2^53: shapes and indices, never large ids). */
export type Data = Float32Array | Uint16Array | Float64Array | Uint8Array;

export interface JsTensor {
  type: DType;
  dims: number[];
  data: Data;
}

const size = (dims: readonly number[]) => dims.reduce((a, b) => a * b, 1);

function tensor(type: DType, dims: number[], data?: Data): JsTensor {
  const n = size(dims);
  if (!data) {
    data = type === 'float32' ? new Float32Array(n) : type === 'int64' ? new Float64Array(n)
      : type === 'float16' ? new Uint16Array(n) : new Uint8Array(n);
  }
  return { type, dims, data };
}

function stridesOf(dims: readonly number[]): number[] {
  const s = new Array<number>(dims.length);
  let acc = 1;
  for (let i = dims.length - 1; i >= 0; i--) { s[i] = acc; acc *= dims[i]; }
  return s;
}

let halfTable: Float32Array | null = null;
/** All 65,536 half values as floats, built on first use (~1 ms; a call per weight took ~80 ms). */
function halves(): Float32Array {
  if (!halfTable) { halfTable = new Float32Array(65536); for (let h = 0; h < 65536; h++) halfTable[h] = halfToFloat(h); }
  return halfTable;
}

/** IEEE half → float (subnormals, infinities and NaN included). */
export function halfToFloat(h: number): number {
  const s = h & 0x8000 ? -1 : 1;
  const e = (h >> 10) & 0x1f;
  const m = h & 0x3ff;
  if (e === 0) return s * m * 2 ** -24;
  if (e === 31) return m ? Number.NaN : s * Number.POSITIVE_INFINITY;
  return s * (1 + m / 1024) * 2 ** (e - 15);
}

// ---- Protobuf (the subset of onnx.proto a model file uses) ---------------------------------

class Reader {
  pos = 0;
  constructor(readonly buf: Uint8Array, readonly end = buf.length, start = 0) { this.pos = start; }

  varint(): number {
    // int64 fields: values up to 2^53 are exact; negative values arrive as 10-byte two's complement
    let lo = 0, hi = 0, shift = 0, b: number;
    do {
      if (this.pos >= this.end) throw new OnnxJsError('truncated protobuf varint');
      b = this.buf[this.pos++];
      if (shift < 28) lo |= (b & 0x7f) << shift;
      else if (shift === 28) { lo |= (b & 0x0f) << 28; hi |= (b & 0x7f) >> 4; }
      else hi |= (b & 0x7f) << (shift - 32);
      shift += 7;
    } while (b & 0x80);
    lo >>>= 0;
    if (hi & 0x80000000) return -((~hi >>> 0) * 4294967296 + (~lo >>> 0) + 1);
    return (hi >>> 0) * 4294967296 + lo;
  }

  /** Field header: [field number, wire type]. */
  key(): [number, number] {
    const k = this.varint();
    return [Math.floor(k / 8), k & 7];
  }

  bytes(): Uint8Array {
    const n = this.varint();
    if (this.pos + n > this.end) throw new OnnxJsError('truncated protobuf field');
    const out = this.buf.subarray(this.pos, this.pos + n);
    this.pos += n;
    return out;
  }

  sub(): Reader {
    const n = this.varint();
    if (this.pos + n > this.end) throw new OnnxJsError('truncated protobuf message');
    const r = new Reader(this.buf, this.pos + n, this.pos);
    this.pos += n;
    return r;
  }

  string(): string { return utf8.decode(this.bytes()); }

  float32(): number {
    if (this.pos + 4 > this.end) throw new OnnxJsError('truncated protobuf float');
    const v = new DataView(this.buf.buffer, this.buf.byteOffset + this.pos, 4).getFloat32(0, true);
    this.pos += 4;
    return v;
  }

  skip(wire: number): void {
    if (wire === 0) this.varint();
    else if (wire === 1) this.pos += 8;
    else if (wire === 2) { const n = this.varint(); this.pos += n; }
    else if (wire === 5) this.pos += 4;
    else throw new OnnxJsError(`unsupported protobuf wire type ${wire} at ${this.pos} of ${this.end}`);
    if (this.pos > this.end) throw new OnnxJsError('truncated protobuf message');
  }

  /** Visit every field of this message; `read` consumes a field and returns true, or false to skip it. */
  each(read: (field: number, wire: number) => boolean): void {
    while (this.pos < this.end) {
      const [f, w] = this.key();
      if (!read(f, w)) this.skip(w);
    }
  }

  /** A repeated int64 field, packed or not. */
  ints(wire: number, into: number[]): void {
    if (wire === 2) { const r = this.sub(); while (r.pos < r.end) into.push(r.varint()); }
    else into.push(this.varint());
  }
}

const utf8 = new TextDecoder();

interface Attr { name: string; f?: number; i?: number; s?: string; t?: JsTensor; floats: number[]; ints: number[] }
interface Node { op: string; name: string; domain: string; inputs: string[]; outputs: string[]; attrs: Map<string, Attr> }
interface ValueInfo { name: string; elemType: number; dims: (number | string)[] }
export interface OnnxGraph {
  nodes: Node[];
  initializers: Map<string, JsTensor>;
  inputs: ValueInfo[];
  outputs: ValueInfo[];
  opset: number;
}

const DTYPES: Record<number, DType> = { 1: 'float32', 7: 'int64', 9: 'bool', 10: 'float16' };

function readTensor(r: Reader): JsTensor & { name: string } {
  const dims: number[] = [];
  let elemType = 0, name = '', raw: Uint8Array | null = null, external = false;
  const floats: number[] = [], int64s: number[] = [], int32s: number[] = [];
  while (r.pos < r.end) {
    const [f, w] = r.key();
    if (f === 1) r.ints(w, dims);
    else if (f === 2) elemType = r.varint();
    else if (f === 4) { if (w === 2) { const s = r.sub(); while (s.pos < s.end) floats.push(s.float32()); } else floats.push(r.float32()); }
    else if (f === 5) r.ints(w, int32s);
    else if (f === 7) r.ints(w, int64s);
    else if (f === 8) name = r.string();
    else if (f === 9) raw = r.bytes();
    else if (f === 14) { external = r.varint() === 1; }
    else r.skip(w);
  }
  const where = name ? `tensor "${name}"` : 'a tensor';
  if (external) throw new OnnxJsError(`${where} keeps its data in an external file, which this runtime cannot read`);
  const type = DTYPES[elemType];
  if (!type) throw new OnnxJsError(`${where} has ONNX data type ${elemType}, which this runtime does not support`);
  const n = size(dims);
  const t = tensor(type, dims);
  if (raw) {
    const bytesPer = type === 'float32' ? 4 : type === 'int64' ? 8 : type === 'float16' ? 2 : 1;
    if (raw.length !== n * bytesPer) throw new OnnxJsError(`${where}: ${raw.length} bytes of data for ${n} values`);
    // ONNX stores little-endian, as every browser's typed arrays are; copy to align
    const copy = raw.slice().buffer;
    if (type === 'float32') t.data = new Float32Array(copy);
    else if (type === 'float16') t.data = new Uint16Array(copy);
    else if (type === 'int64') t.data = Float64Array.from(new BigInt64Array(copy), Number);
    else for (let i = 0; i < n; i++) t.data[i] = raw[i] ? 1 : 0;
  } else {
    const src = type === 'float32' ? floats : type === 'int64' ? int64s : int32s;
    if (src.length !== n) throw new OnnxJsError(`${where}: ${src.length} values for shape [${dims.join(', ')}]`);
    t.data.set(src);
  }
  return { ...t, name };
}

function readAttr(r: Reader): Attr {
  const a: Attr = { name: '', floats: [], ints: [] };
  while (r.pos < r.end) {
    const [f, w] = r.key();
    if (f === 1) a.name = r.string();
    else if (f === 2) a.f = r.float32();
    else if (f === 3) a.i = r.varint();
    else if (f === 4) a.s = r.string();
    else if (f === 5) a.t = readTensor(r.sub());
    else if (f === 7) { if (w === 2) { const s = r.sub(); while (s.pos < s.end) a.floats.push(s.float32()); } else a.floats.push(r.float32()); }
    else if (f === 8) r.ints(w, a.ints);
    else r.skip(w);
  }
  return a;
}

function readNode(r: Reader): Node {
  const n: Node = { op: '', name: '', domain: '', inputs: [], outputs: [], attrs: new Map() };
  while (r.pos < r.end) {
    const [f, w] = r.key();
    if (f === 1) n.inputs.push(r.string());
    else if (f === 2) n.outputs.push(r.string());
    else if (f === 3) n.name = r.string();
    else if (f === 4) n.op = r.string();
    else if (f === 5) { const a = readAttr(r.sub()); n.attrs.set(a.name, a); }
    else if (f === 7) n.domain = r.string();
    else r.skip(w);
  }
  return n;
}

function readValueInfo(r: Reader): ValueInfo {
  const v: ValueInfo = { name: '', elemType: 0, dims: [] };
  const dim = (m: Reader): number | string => {              // TensorShapeProto.Dimension
    let d: number | string = '?';
    m.each((f) => {
      if (f === 1) d = m.varint();
      else if (f === 2) d = m.string();
      else return false;
      return true;
    });
    return d;
  };
  const tensorType = (m: Reader) => m.each((f) => {          // TypeProto.Tensor
    if (f === 1) v.elemType = m.varint();
    else if (f === 2) {
      const shape = m.sub();                                 // TensorShapeProto
      shape.each((sf) => { if (sf !== 1) return false; v.dims.push(dim(shape.sub())); return true; });
    }
    else return false;
    return true;
  });
  r.each((f) => {
    if (f === 1) v.name = r.string();
    else if (f === 2) {
      const type = r.sub();                                  // TypeProto: tensor_type
      type.each((tf) => { if (tf !== 1) return false; tensorType(type.sub()); return true; });
    }
    else return false;
    return true;
  });
  return v;
}

/** Decode an ONNX ModelProto. Throws OnnxJsError on anything malformed or out of scope. */
export function parseOnnx(bytes: Uint8Array): OnnxGraph {
  const r = new Reader(bytes);
  let graph: Reader | null = null;
  let opset = 0;
  while (r.pos < r.end) {
    const [f, w] = r.key();
    if (f === 7) graph = r.sub();
    else if (f === 8) {
      const o = r.sub();
      let domain = '', version = 0;
      o.each((of) => {
        if (of === 1) domain = o.string();
        else if (of === 2) version = o.varint();
        else return false;
        return true;
      });
      if (domain === '' || domain === 'ai.onnx') opset = version;
    } else r.skip(w);
  }
  if (!graph) throw new OnnxJsError('not an ONNX model: no graph found');
  const g: OnnxGraph = { nodes: [], initializers: new Map(), inputs: [], outputs: [], opset };
  while (graph.pos < graph.end) {
    const [f, w] = graph.key();
    if (f === 1) g.nodes.push(readNode(graph.sub()));
    else if (f === 5) { const t = readTensor(graph.sub()); g.initializers.set(t.name, { type: t.type, dims: t.dims, data: t.data }); }
    else if (f === 11) g.inputs.push(readValueInfo(graph.sub()));
    else if (f === 12) g.outputs.push(readValueInfo(graph.sub()));
    else graph.skip(w);
  }
  if (opset && opset < 13) throw new OnnxJsError(`opset ${opset}: this runtime implements opset 13 and later`);
  // initializers may also be listed as graph inputs (older exporters): those are not feeds
  g.inputs = g.inputs.filter((v) => !g.initializers.has(v.name));
  return g;
}

// ---- Operators -----------------------------------------------------------------------------

type Op = (inputs: (JsTensor | undefined)[], node: Node) => JsTensor[];

const attrInt = (n: Node, name: string, dflt: number) => n.attrs.get(name)?.i ?? dflt;
const attrFloat = (n: Node, name: string, dflt: number) => n.attrs.get(name)?.f ?? dflt;
const attrInts = (n: Node, name: string): number[] | undefined => n.attrs.get(name)?.ints;

function need(t: JsTensor | undefined, node: Node, i: number): JsTensor {
  if (!t) throw new OnnxJsError(`${nodeName(node)}: input ${i} is missing`);
  return t;
}

function nodeName(n: Node): string {
  return `${n.op} node "${n.name || n.outputs[0]}"`;
}

const normAxis = (a: number, rank: number) => (a < 0 ? a + rank : a);
const ints = (t: JsTensor | undefined): number[] => (t ? Array.from(t.data as Float64Array) : []);

function broadcastDims(a: readonly number[], b: readonly number[], node: Node): number[] {
  const n = Math.max(a.length, b.length);
  const out = new Array<number>(n);
  for (let i = 0; i < n; i++) {
    const x = a[a.length - n + i] ?? 1, y = b[b.length - n + i] ?? 1;
    if (x !== y && x !== 1 && y !== 1) throw new OnnxJsError(`${nodeName(node)}: shapes [${a.join(', ')}] and [${b.join(', ')}] do not broadcast`);
    out[i] = x === 1 ? y : x;
  }
  return out;
}

/** Strides of `dims` read as the broadcast shape `out` (0 where a dimension is broadcast). */
function broadcastStrides(dims: readonly number[], out: readonly number[]): number[] {
  const s = stridesOf(dims);
  const r = new Array<number>(out.length).fill(0);
  for (let i = 0; i < dims.length; i++) {
    const o = out.length - dims.length + i;
    r[o] = dims[i] === 1 ? 0 : s[i];
  }
  return r;
}

/** o[oo + i] = x[xo + i·xs] ∘ y[yo + i·ys] for i < n: one function per operator, so V8 keeps each loop monomorphic. */
type Kernel = (o: Data, oo: number, x: Data, xo: number, xs: number, y: Data, yo: number, ys: number, n: number) => void;
const KERNELS = {
  add: ((o, oo, x, xo, xs, y, yo, ys, n) => { for (let i = 0; i < n; i++) o[oo + i] = x[xo + i * xs] + y[yo + i * ys]; }) as Kernel,
  sub: ((o, oo, x, xo, xs, y, yo, ys, n) => { for (let i = 0; i < n; i++) o[oo + i] = x[xo + i * xs] - y[yo + i * ys]; }) as Kernel,
  mul: ((o, oo, x, xo, xs, y, yo, ys, n) => { for (let i = 0; i < n; i++) o[oo + i] = x[xo + i * xs] * y[yo + i * ys]; }) as Kernel,
  div: ((o, oo, x, xo, xs, y, yo, ys, n) => { for (let i = 0; i < n; i++) o[oo + i] = x[xo + i * xs] / y[yo + i * ys]; }) as Kernel,
  idiv: ((o, oo, x, xo, xs, y, yo, ys, n) => { for (let i = 0; i < n; i++) o[oo + i] = Math.trunc(x[xo + i * xs] / y[yo + i * ys]); }) as Kernel,
  pow: ((o, oo, x, xo, xs, y, yo, ys, n) => { for (let i = 0; i < n; i++) o[oo + i] = x[xo + i * xs] ** y[yo + i * ys]; }) as Kernel,
  first: ((o, oo, x, xo, xs, _y, _yo, _ys, n) => { for (let i = 0; i < n; i++) o[oo + i] = x[xo + i * xs]; }) as Kernel,
};

function binary(kernel: Kernel, intKernel?: Kernel): Op {
  return ([a0, b0], node) => {
    const a = need(a0, node, 0), b = need(b0, node, 1);
    if (a.type !== b.type) throw new OnnxJsError(`${nodeName(node)}: inputs are ${a.type} and ${b.type}`);
    const k = a.type === 'int64' && intKernel ? intKernel : kernel;
    const dims = broadcastDims(a.dims, b.dims, node);
    const out = tensor(a.type, dims);
    const o = out.data, x = a.data, y = b.data;
    const n = o.length;
    if (n === 0) return [out];
    if ((x.length === n || x.length === 1) && (y.length === n || y.length === 1)) {
      k(o, 0, x, 0, x.length === 1 ? 0 : 1, y, 0, y.length === 1 ? 0 : 1, n);
      return [out];
    }
    // b repeats along the leading dims of a (a bias add), or a along b's
    if (x.length === n && sameSuffix(a.dims, b.dims)) {
      for (let i = 0; i < n; i += y.length) k(o, i, x, i, 1, y, 0, 1, y.length);
      return [out];
    }
    if (y.length === n && sameSuffix(b.dims, a.dims)) {
      for (let i = 0; i < n; i += x.length) k(o, i, x, 0, 1, y, i, 1, x.length);
      return [out];
    }
    // general broadcast: the kernel runs along the last dimension, an index walks the others
    const r = dims.length, last = dims[r - 1];
    const sa = broadcastStrides(a.dims, dims), sb = broadcastStrides(b.dims, dims);
    const idx = new Array<number>(r).fill(0);
    let ia = 0, ib = 0;
    for (let i = 0; i < n; i += last) {
      k(o, i, x, ia, sa[r - 1], y, ib, sb[r - 1], last);
      for (let d = r - 2; d >= 0; d--) {
        idx[d]++; ia += sa[d]; ib += sb[d];
        if (idx[d] < dims[d]) break;
        ia -= sa[d] * dims[d]; ib -= sb[d] * dims[d]; idx[d] = 0;
      }
    }
    return [out];
  };
}

/** Is `b` (without leading 1s) the trailing part of `a`? */
function sameSuffix(a: readonly number[], b: readonly number[]): boolean {
  let k = 0;
  while (k < b.length && b[k] === 1) k++;
  const tail = b.slice(k);
  if (tail.length > a.length) return false;
  return tail.every((d, i) => d === a[a.length - tail.length + i]);
}

function unary(f: (x: number) => number): Op {
  return ([x0], node) => {
    const x = need(x0, node, 0);
    if (x.type !== 'float32') throw new OnnxJsError(`${nodeName(node)}: expects float32, got ${x.type}`);
    const out = tensor('float32', [...x.dims]);
    const o = out.data, d = x.data;
    for (let i = 0; i < d.length; i++) o[i] = f(d[i]);
    return [out];
  };
}

/** erf to float32 precision (W. J. Cody's rational approximations, |error| < 1e-7 relative). */
export function erf(x: number): number {
  const ax = Math.abs(x);
  if (ax < 0.5) {
    const t = x * x;
    const p = (((0.18577770618460315 * t + 3.1611237438705655) * t + 113.86415415105016) * t + 377.485237685302) * t + 3209.3775891384694;
    const q = (((t + 23.601290952344122) * t + 244.02463793444417) * t + 1282.6165260773723) * t + 2844.236833439171;
    return (x * p) / q;
  }
  if (ax >= 6) return x > 0 ? 1 : -1;
  let erfc: number;
  if (ax < 4) {
    const p = (((((((5.641884969886701e-09 * ax + 0.5641895835477551) * ax + 8.883149794388377) * ax + 66.11919063714163) * ax + 298.6351381974001) * ax + 881.952221241769) * ax + 1712.0476126340707) * ax + 2051.0783778260716) * ax + 1230.3393547979972;
    const q = (((((((ax + 15.744926110709835) * ax + 117.6939508913125) * ax + 537.1811018620099) * ax + 1621.3895745666903) * ax + 3290.7992357334597) * ax + 4362.619090143247) * ax + 3439.3676741437216) * ax + 1230.3393548037495;
    erfc = Math.exp(-ax * ax) * p / q;
  } else {
    const z = 1 / (ax * ax);
    const p = ((((0.023073441764940174 * z + 0.21528804437448926) * z + 0.12740116116024736) * z + 0.022231924595735104) * z + 0.0014216191932278934) * z + 2.858236858752838e-05;
    const q = ((((z + 1.284260096144911) * z + 0.46823821248086517) * z + 0.06592061205878341) * z + 0.003782668539958036) * z + 0.0001007968218946052;
    erfc = (Math.exp(-ax * ax) / ax) * (0.5641895835477563 - (z * p) / q);
  }
  return x > 0 ? 1 - erfc : erfc - 1;
}

function transpose(x: JsTensor, perm: number[]): JsTensor {
  const r = x.dims.length;
  const dims = perm.map((p) => x.dims[p]);
  const out = tensor(x.type, dims);
  const src = stridesOf(x.dims);
  const s = perm.map((p) => src[p]);          // source stride of each output dimension
  const o = out.data, d = x.data, n = o.length;
  if (r === 0 || n === 0) { o.set(d); return out; }
  const last = dims[r - 1], sl = s[r - 1];
  const idx = new Array<number>(r).fill(0);
  let base = 0;
  for (let i = 0; i < n; i += last) {
    for (let j = 0, k = base; j < last; j++, k += sl) o[i + j] = d[k];
    for (let dd = r - 2; dd >= 0; dd--) {
      idx[dd]++; base += s[dd];
      if (idx[dd] < dims[dd]) break;
      base -= s[dd] * dims[dd]; idx[dd] = 0;
    }
  }
  return out;
}

/**
 * C[M,N] = A[M,K] · B[K,N] for row-major blocks at the given offsets. Two rows of A and four of
 * B per pass over a float64 accumulator: ~4x the plain triple loop in V8 (scratch benchmark,
 * 0.7 → 2.7 GFLOP/s on one core), which is what the first motion waits for.
 */
function gemm(a: Float32Array, ao: number, b: Float32Array, bo: number, c: Float32Array, co: number, M: number, K: number, N: number, acc: Float64Array) {
  let i = 0;
  for (; i + 1 < M; i += 2) {
    acc.fill(0, 0, 2 * N);
    const ar = ao + i * K, as = ar + K;
    let k = 0;
    for (; k + 3 < K; k += 4) {
      const x0 = a[ar + k], x1 = a[ar + k + 1], x2 = a[ar + k + 2], x3 = a[ar + k + 3];
      const y0 = a[as + k], y1 = a[as + k + 1], y2 = a[as + k + 2], y3 = a[as + k + 3];
      const r0 = bo + k * N, r1 = r0 + N, r2 = r1 + N, r3 = r2 + N;
      for (let j = 0; j < N; j++) {
        const b0 = b[r0 + j], b1 = b[r1 + j], b2 = b[r2 + j], b3 = b[r3 + j];
        acc[j] += x0 * b0 + x1 * b1 + x2 * b2 + x3 * b3;
        acc[N + j] += y0 * b0 + y1 * b1 + y2 * b2 + y3 * b3;
      }
    }
    for (; k < K; k++) {
      const x = a[ar + k], y = a[as + k], r = bo + k * N;
      for (let j = 0; j < N; j++) { const v = b[r + j]; acc[j] += x * v; acc[N + j] += y * v; }
    }
    const cr = co + i * N;
    for (let j = 0; j < 2 * N; j++) c[cr + j] = acc[j];
  }
  for (; i < M; i++) {
    acc.fill(0, 0, N);
    const ar = ao + i * K;
    for (let k = 0; k < K; k++) {
      const x = a[ar + k], r = bo + k * N;
      for (let j = 0; j < N; j++) acc[j] += x * b[r + j];
    }
    const cr = co + i * N;
    for (let j = 0; j < N; j++) c[cr + j] = acc[j];
  }
}

const matmul: Op = ([a0, b0], node) => {
  const a = need(a0, node, 0), b = need(b0, node, 1);
  if (a.type !== 'float32' || b.type !== 'float32') throw new OnnxJsError(`${nodeName(node)}: expects float32 inputs`);
  const ad = a.dims.length === 1 ? [1, a.dims[0]] : a.dims;
  const bd = b.dims.length === 1 ? [b.dims[0], 1] : b.dims;
  const M = ad[ad.length - 2], K = ad[ad.length - 1], N = bd[bd.length - 1];
  if (bd[bd.length - 2] !== K) throw new OnnxJsError(`${nodeName(node)}: [${a.dims.join(', ')}] × [${b.dims.join(', ')}] do not multiply`);
  const batch = broadcastDims(ad.slice(0, -2), bd.slice(0, -2), node);
  const dims = [...batch, M, N];
  const out = tensor('float32', dims);
  const sa = broadcastStrides(ad.slice(0, -2), batch), sb = broadcastStrides(bd.slice(0, -2), batch);
  const nb = size(batch);
  const acc = new Float64Array(2 * N);
  const idx = new Array<number>(batch.length).fill(0);
  for (let p = 0; p < nb; p++) {
    let ia = 0, ib = 0;
    for (let d = 0; d < batch.length; d++) { ia += idx[d] * sa[d]; ib += idx[d] * sb[d]; }
    gemm(a.data as Float32Array, ia * M * K, b.data as Float32Array, ib * K * N, out.data as Float32Array, p * M * N, M, K, N, acc);
    for (let d = batch.length - 1; d >= 0; d--) { if (++idx[d] < batch[d]) break; idx[d] = 0; }
  }
  if (a.dims.length === 1) dims.splice(-2, 1);
  if (b.dims.length === 1) dims.splice(-1, 1);
  out.dims = dims;
  return [out];
};

/** Apply `f` to every line of `x` along `axis` (reductions and softmax). */
function alongAxis(x: JsTensor, axis: number, f: (src: Data, start: number, stride: number, n: number, dst: Data, dstStart: number) => void, dst: JsTensor, dstStrideMode: 'same' | 'reduced') {
  const dims = x.dims;
  const inner = size(dims.slice(axis + 1)), n = dims[axis], outer = size(dims.slice(0, axis));
  for (let o = 0; o < outer; o++) {
    for (let i = 0; i < inner; i++) {
      const start = o * n * inner + i;
      f(x.data, start, inner, n, dst.data, dstStrideMode === 'same' ? start : o * inner + i);
    }
  }
}

function reduce(kind: 'l2' | 'min'): Op {
  return ([x0, axesT], node) => {
    const x = need(x0, node, 0);
    const r = x.dims.length;
    let axes = axesT ? ints(axesT) : attrInts(node, 'axes') ?? [];
    if (axes.length === 0) {
      if (attrInt(node, 'noop_with_empty_axes', 0)) return [x];
      axes = x.dims.map((_, i) => i);
    }
    axes = [...new Set(axes.map((a) => normAxis(a, r)))].sort((p, q) => q - p);
    let cur = x;
    for (const axis of axes) {
      const dims = [...cur.dims];
      dims[axis] = 1;
      const out = tensor(cur.type, dims);
      alongAxis(cur, axis, (s, start, stride, n, d, ds) => {
        let v = kind === 'min' ? Number.POSITIVE_INFINITY : 0;
        for (let k = 0, j = start; k < n; k++, j += stride) v = kind === 'min' ? Math.min(v, s[j]) : v + s[j] * s[j];
        d[ds] = kind === 'l2' ? Math.sqrt(v) : v;
      }, out, 'reduced');
      cur = out;
    }
    const keep = attrInt(node, 'keepdims', 1);
    return [keep ? cur : { ...cur, dims: cur.dims.filter((_, i) => !axes.includes(i)) }];
  };
}

function sliceRange(dim: number, start: number, end: number, step: number): number[] {
  const clamp = (v: number, lo: number, hi: number) => Math.min(hi, Math.max(lo, v));
  let s = start < 0 ? start + dim : start, e = end < 0 ? end + dim : end;
  const out: number[] = [];
  if (step > 0) {
    s = clamp(s, 0, dim); e = clamp(e, 0, dim);
    for (let i = s; i < e; i += step) out.push(i);
  } else {
    s = clamp(s, -1, dim - 1); e = clamp(e, -1, dim - 1);
    for (let i = s; i > e; i += step) out.push(i);
  }
  return out;
}

/** Gather along several axes at once: `pick[d]` lists the source indices kept on axis d. */
function pickIndices(x: JsTensor, pick: number[][]): JsTensor {
  const dims = pick.map((p) => p.length);
  const out = tensor(x.type, dims);
  const s = stridesOf(x.dims);
  const n = out.data.length, r = dims.length;
  if (n === 0) return out;
  const lastPick = pick[r - 1];
  if (r > 1 && lastPick.every((v, i) => v === lastPick[0] + i)) {
    // whole runs along the last axis: copy them as blocks
    const run = lastPick.length, idx = new Array<number>(r - 1).fill(0);
    for (let i = 0; i < n; i += run) {
      let k = lastPick[0];
      for (let d = 0; d < r - 1; d++) k += pick[d][idx[d]] * s[d];
      out.data.set(x.data.subarray(k, k + run), i);
      for (let d = r - 2; d >= 0; d--) { if (++idx[d] < dims[d]) break; idx[d] = 0; }
    }
    return out;
  }
  const idx = new Array<number>(r).fill(0);
  for (let i = 0; i < n; i++) {
    let k = 0;
    for (let d = 0; d < r; d++) k += pick[d][idx[d]] * s[d];
    out.data[i] = x.data[k];
    for (let d = r - 1; d >= 0; d--) { if (++idx[d] < dims[d]) break; idx[d] = 0; }
  }
  return out;
}

const OPS: Record<string, Op> = {
  Identity: ([x], node) => [need(x, node, 0)],
  Constant: (_, node) => {
    const t = node.attrs.get('value')?.t;
    if (!t) throw new OnnxJsError(`${nodeName(node)}: only the "value" attribute is supported`);
    return [t];
  },
  Cast: ([x0], node) => {
    const x = need(x0, node, 0);
    const to = DTYPES[attrInt(node, 'to', 0)];
    if (!to || to === 'float16') throw new OnnxJsError(`${nodeName(node)}: cast to ONNX type ${attrInt(node, 'to', 0)} is not supported`);
    const out = tensor(to, [...x.dims]);
    const d = x.data, o = out.data;
    if (x.type === 'float16' && to === 'float32') {
      const table = halves();
      for (let i = 0; i < d.length; i++) o[i] = table[d[i]];
    } else {
      const table = x.type === 'float16' ? halves() : null;
      for (let i = 0; i < d.length; i++) {
        const v = table ? table[d[i]] : d[i];
        o[i] = to === 'int64' ? Math.trunc(v) : to === 'bool' ? (v ? 1 : 0) : v;
      }
    }
    return [out];
  },
  Shape: ([x0], node) => {
    const x = need(x0, node, 0);
    const r = x.dims.length;
    const clamp = (v: number) => Math.min(r, Math.max(0, v < 0 ? v + r : v));
    const dims = x.dims.slice(clamp(attrInt(node, 'start', 0)), clamp(attrInt(node, 'end', r)));
    return [tensor('int64', [dims.length], Float64Array.from(dims))];
  },
  Transpose: ([x0], node) => {
    const x = need(x0, node, 0);
    const perm = attrInts(node, 'perm')?.length ? attrInts(node, 'perm')! : x.dims.map((_, i) => x.dims.length - 1 - i);
    return [transpose(x, perm)];
  },
  Reshape: ([x0, s0], node) => {
    const x = need(x0, node, 0);
    const want = ints(need(s0, node, 1));
    const allowZero = attrInt(node, 'allowzero', 0);
    const dims = want.map((d, i) => (d === 0 && !allowZero ? x.dims[i] : d));
    const known = dims.reduce((a, d) => (d === -1 ? a : a * d), 1);
    const inferred = dims.indexOf(-1);
    if (inferred >= 0) dims[inferred] = known ? x.data.length / known : 0;
    if (size(dims) !== x.data.length || !dims.every(Number.isInteger)) {
      throw new OnnxJsError(`${nodeName(node)}: cannot reshape [${x.dims.join(', ')}] to [${want.join(', ')}]`);
    }
    return [{ type: x.type, dims, data: x.data }];
  },
  Unsqueeze: ([x0, a0], node) => {
    const x = need(x0, node, 0);
    const axes = a0 ? ints(a0) : attrInts(node, 'axes') ?? [];
    const r = x.dims.length + axes.length;
    const dims = [...x.dims];
    for (const a of axes.map((v) => normAxis(v, r)).sort((p, q) => p - q)) dims.splice(a, 0, 1);
    return [{ type: x.type, dims, data: x.data }];
  },
  Squeeze: ([x0, a0], node) => {
    const x = need(x0, node, 0);
    const r = x.dims.length;
    const axes = (a0 ? ints(a0) : attrInts(node, 'axes') ?? []).map((a) => normAxis(a, r));
    const dims = x.dims.filter((d, i) => (axes.length ? !axes.includes(i) : d !== 1));
    return [{ type: x.type, dims, data: x.data }];
  },
  Expand: ([x0, s0], node) => {
    const x = need(x0, node, 0);
    const dims = broadcastDims(x.dims, ints(need(s0, node, 1)), node);
    // x broadcast against a tensor of that shape, keeping x's values
    return binary(KERNELS.first)([x, tensor(x.type, dims)], node);
  },
  Concat: (inputs, node) => {
    const xs = inputs.filter((t): t is JsTensor => !!t && t.data.length > 0);
    if (!xs.length) throw new OnnxJsError(`${nodeName(node)}: nothing to concatenate`);
    const r = xs[0].dims.length;
    const axis = normAxis(attrInt(node, 'axis', 0), r);
    const dims = [...xs[0].dims];
    dims[axis] = xs.reduce((a, t) => a + t.dims[axis], 0);
    const out = tensor(xs[0].type, dims);
    const outer = size(dims.slice(0, axis));
    let off = 0;
    const rowOut = size(dims.slice(axis));
    for (const t of xs) {
      const row = size(t.dims.slice(axis));
      for (let o = 0; o < outer; o++) out.data.set(t.data.subarray(o * row, (o + 1) * row), o * rowOut + off);
      off += row;
    }
    return [out];
  },
  Slice: ([x0, st, en, ax, sp], node) => {
    const x = need(x0, node, 0);
    const r = x.dims.length;
    const starts = ints(need(st, node, 1)), ends = ints(need(en, node, 2));
    const axes = ax ? ints(ax).map((a) => normAxis(a, r)) : starts.map((_, i) => i);
    const steps = sp ? ints(sp) : starts.map(() => 1);
    const pick = x.dims.map((d) => Array.from({ length: d }, (_, i) => i));
    axes.forEach((a, i) => {
      if (steps[i] === 0) throw new OnnxJsError(`${nodeName(node)}: step 0`);
      pick[a] = sliceRange(x.dims[a], starts[i], ends[i], steps[i]);
    });
    return [pickIndices(x, pick)];
  },
  Gather: ([x0, i0], node) => {
    const x = need(x0, node, 0), ix = need(i0, node, 1);
    const r = x.dims.length;
    const axis = normAxis(attrInt(node, 'axis', 0), r);
    const n = x.dims[axis];
    const idx = ints(ix).map((v) => {
      const k = v < 0 ? v + n : v;
      if (!(k >= 0 && k < n)) throw new OnnxJsError(`${nodeName(node)}: index ${v} is outside 0..${n - 1}`);
      return k;
    });
    const outer = size(x.dims.slice(0, axis)), inner = size(x.dims.slice(axis + 1));
    const dims = [...x.dims.slice(0, axis), ...ix.dims, ...x.dims.slice(axis + 1)];
    const out = tensor(x.type, dims);
    let o = 0;
    for (let a = 0; a < outer; a++) {
      for (const k of idx) {
        const s = (a * n + k) * inner;
        out.data.set(x.data.subarray(s, s + inner), o);
        o += inner;
      }
    }
    return [out];
  },
  GatherND: ([x0, i0], node) => {
    const x = need(x0, node, 0), ix = need(i0, node, 1);
    if (attrInt(node, 'batch_dims', 0) !== 0) throw new OnnxJsError(`${nodeName(node)}: batch_dims ≠ 0 is not supported`);
    const q = ix.dims[ix.dims.length - 1];
    const inner = size(x.dims.slice(q));
    const s = stridesOf(x.dims);
    const rows = ix.data.length / q;
    const out = tensor(x.type, [...ix.dims.slice(0, -1), ...x.dims.slice(q)]);
    for (let i = 0; i < rows; i++) {
      let k = 0;
      for (let d = 0; d < q; d++) {
        const v = ix.data[i * q + d];
        const kd = v < 0 ? v + x.dims[d] : v;
        if (!(kd >= 0 && kd < x.dims[d])) throw new OnnxJsError(`${nodeName(node)}: index ${v} is outside 0..${x.dims[d] - 1}`);
        k += kd * s[d];
      }
      out.data.set(x.data.subarray(k, k + inner), i * inner);
    }
    return [out];
  },
  Add: binary(KERNELS.add),
  Sub: binary(KERNELS.sub),
  Mul: binary(KERNELS.mul),
  Div: binary(KERNELS.div, KERNELS.idiv),
  Pow: binary(KERNELS.pow),
  MatMul: matmul,
  Erf: unary(erf),
  Tanh: unary(Math.tanh),
  Sqrt: unary(Math.sqrt),
  Exp: unary(Math.exp),
  Neg: ([x0], node) => binary(KERNELS.mul)([need(x0, node, 0), tensor('float32', [], Float32Array.of(-1))], node),
  Clip: ([x0, lo, hi], node) => {
    const x = need(x0, node, 0);
    const min = lo?.data.length ? lo.data[0] : Number.NEGATIVE_INFINITY;
    const max = hi?.data.length ? hi.data[0] : Number.POSITIVE_INFINITY;
    const out = tensor(x.type, [...x.dims]);
    for (let i = 0; i < x.data.length; i++) out.data[i] = Math.min(max, Math.max(min, x.data[i]));
    return [out];
  },
  Softmax: ([x0], node) => {
    const x = need(x0, node, 0);
    const axis = normAxis(attrInt(node, 'axis', -1), x.dims.length);
    const out = tensor('float32', [...x.dims]);
    alongAxis(x, axis, (s, start, stride, n, d) => {
      let m = Number.NEGATIVE_INFINITY;
      for (let k = 0, j = start; k < n; k++, j += stride) m = Math.max(m, s[j]);
      let sum = 0;
      for (let k = 0, j = start; k < n; k++, j += stride) { const e = Math.exp(s[j] - m); d[j] = e; sum += e; }
      for (let k = 0, j = start; k < n; k++, j += stride) d[j] /= sum;
    }, out, 'same');
    return [out];
  },
  LayerNormalization: ([x0, w0, b0], node) => {
    const x = need(x0, node, 0), w = need(w0, node, 1);
    if (node.outputs.length > 1 && node.outputs.slice(1).some(Boolean)) {
      throw new OnnxJsError(`${nodeName(node)}: the optional Mean/InvStdDev outputs are not supported`);
    }
    const axis = normAxis(attrInt(node, 'axis', -1), x.dims.length);
    const eps = attrFloat(node, 'epsilon', 1e-5);
    const m = size(x.dims.slice(axis));
    const out = tensor('float32', [...x.dims]);
    const d = x.data, o = out.data, wd = w.data, bd = b0?.data;
    for (let s = 0; s < d.length; s += m) {
      let mean = 0;
      for (let j = 0; j < m; j++) mean += d[s + j];
      mean /= m;
      let v = 0;
      for (let j = 0; j < m; j++) { const c = d[s + j] - mean; v += c * c; }
      const inv = 1 / Math.sqrt(v / m + eps);
      for (let j = 0; j < m; j++) o[s + j] = (d[s + j] - mean) * inv * wd[j] + (bd ? bd[j] : 0);
    }
    return [out];
  },
  ReduceL2: reduce('l2'),
  ReduceMin: reduce('min'),
};

/** The operators this runtime implements (for messages and tests). */
export const SUPPORTED_OPS = Object.keys(OPS).sort();

// ---- Session -------------------------------------------------------------------------------

export interface Feed { type: string; dims: readonly number[]; data: unknown }

/** What the app needs of a session of this runtime (JsSession, or one in a worker: web/js-runtime.ts). */
export interface JsSessionLike {
  readonly inputNames: string[];
  readonly outputNames: string[];
  run(feeds: Record<string, Feed>): Promise<Record<string, JsTensor>>;
  release(): Promise<void>;
}

/**
 * Runs one parsed graph. Mirrors the part of onnxruntime's InferenceSession the app uses:
 * `inputNames`, `outputNames`, `run(feeds)` → `{ name: { type, dims, data } }`, `release()`.
 */
export class JsSession implements JsSessionLike {
  readonly inputNames: string[];
  readonly outputNames: string[];
  private readonly constants = new Map<string, JsTensor>();
  private readonly plan: { node: Node; op: Op; free: string[] }[] = [];

  private constructor(private readonly graph: OnnxGraph) {
    this.inputNames = graph.inputs.map((v) => v.name);
    this.outputNames = graph.outputs.map((v) => v.name);
    const unsupported = [...new Set(graph.nodes.filter((n) => (n.domain && n.domain !== 'ai.onnx') || !OPS[n.op]).map((n) => (n.domain ? `${n.domain}.${n.op}` : n.op)))];
    if (unsupported.length) {
      throw new OnnxJsError(`the JavaScript runtime does not implement ${unsupported.map((o) => `"${o}"`).join(', ')} (it has ${SUPPORTED_OPS.length} operators); use onnxruntime`);
    }
    for (const [name, t] of graph.initializers) this.constants.set(name, t);
    this.fold();
    this.schedule();
  }

  static async create(bytes: Uint8Array): Promise<JsSession> {
    return new JsSession(parseOnnx(bytes));
  }

  /** Evaluate, once, every node whose inputs are all constants (weight casts, transposes). */
  private fold(): void {
    for (const node of this.graph.nodes) {
      if (node.op === 'Shape' || !node.inputs.every((i) => !i || this.constants.has(i))) continue;
      const outs = OPS[node.op](node.inputs.map((i) => (i ? this.constants.get(i) : undefined)), node);
      node.outputs.forEach((o, k) => { if (o) this.constants.set(o, outs[k]); });
    }
  }

  /** Order of work for run(): every node not folded, and the values each one frees. */
  private schedule(): void {
    const live = this.graph.nodes.filter((n) => !n.outputs.every((o) => !o || this.constants.has(o)));
    const lastUse = new Map<string, number>();
    live.forEach((n, k) => { for (const i of n.inputs) if (i && !this.constants.has(i)) lastUse.set(i, k); });
    const keep = new Set(this.outputNames);
    for (const [k, n] of live.entries()) {
      const free = n.inputs.filter((i) => i && lastUse.get(i) === k && !keep.has(i));
      this.plan.push({ node: n, op: OPS[n.op], free: [...new Set(free)] });
    }
  }

  async run(feeds: Record<string, Feed>): Promise<Record<string, JsTensor>> {
    const values = new Map<string, JsTensor>();
    for (const v of this.graph.inputs) {
      const f = feeds[v.name];
      if (!f) throw new OnnxJsError(`input "${v.name}" was not given`);
      const type = f.type as DType;
      const data = type === 'int64'
        ? Float64Array.from(f.data as ArrayLike<bigint | number>, Number)
        : type === 'float32' ? (f.data as Float32Array) : null;
      if (!data) throw new OnnxJsError(`input "${v.name}": type ${f.type} is not supported`);
      const want = DTYPES[v.elemType];
      if (want && want !== type) throw new OnnxJsError(`input "${v.name}" must be ${want}, got ${type}`);
      if (v.dims.length !== f.dims.length || v.dims.some((d, i) => typeof d === 'number' && d > 0 && d !== f.dims[i])) {
        throw new OnnxJsError(`input "${v.name}" has shape [${f.dims.join(', ')}], the model expects [${v.dims.join(', ')}]`);
      }
      values.set(v.name, { type, dims: [...f.dims], data });
    }
    const get = (name: string) => (name ? values.get(name) ?? this.constants.get(name) : undefined);
    for (const { node, op, free } of this.plan) {
      const ins = node.inputs.map((i) => {
        const t = get(i);
        if (i && !t) throw new OnnxJsError(`${nodeName(node)}: input "${i}" is not computed before it is used`);
        return t;
      });
      const outs = op(ins, node);
      node.outputs.forEach((o, k) => { if (o) values.set(o, outs[k]); });
      for (const f of free) values.delete(f);
    }
    const result: Record<string, JsTensor> = {};
    for (const name of this.outputNames) {
      const t = get(name);
      if (!t) throw new OnnxJsError(`output "${name}" was not computed`);
      result[name] = t;
    }
    return result;
  }

  async release(): Promise<void> {
    this.constants.clear();
  }
}
