/**
 * Sequences: a list of steps (action, seed?, frames?) played as one continuous motion. Each clip
 * is moved onto the end of the motion so far (position and facing), joined by a short blend, and
 * an unpinned step picks, among a batch of candidate seeds, the clip whose first frames best match.
 *
 * The algorithm is specified once in docs/contract.md ("Sequences"); export/actformer/sequence.py
 * implements the same text, and tests/fixtures/<id>-sequence-golden.json checks both agree.
 * Framework-free: the model is a function that returns joints for (class, seed, batch).
 */
import type { ClassMeta } from './model';
import type { Motion } from './skeleton';

export interface SequenceStep {
  /** Class index. */
  action: number;
  /** A pinned seed, or null to choose among candidates. */
  seed: number | null;
  /** Frames of the clip used (null: all but the options' tail). */
  frames: number | null;
}

export interface SequenceOptions {
  /** Seed S: an unpinned step i >= 1 tries seeds S + 16 i + k; step 0 unpinned uses S. */
  seed: number;
  /** Candidate clips per unpinned step (1 = blending alone). */
  candidates: number;
  /** Frames of each transition. */
  blend: number;
  /** Frames left out at the end of a clip whose step gives no frames (the shipped clips snap there). */
  tail: number;
  loop: boolean;
  inPlace: boolean;
  footCleanup: boolean;
}

export const DEFAULT_SEQUENCE_OPTIONS: Readonly<SequenceOptions> = {
  seed: 0, candidates: 8, blend: 8, tail: 4, loop: false, inPlace: false, footCleanup: false,
};
export const MAX_CANDIDATES = 32;
export const MAX_STEPS = 64;

/** The model as the composer sees it. */
export interface SequenceModel {
  persons: number;
  frames: number;
  fps: number;
  numJoints: number;
  parents: readonly number[];
  limbLengths: ArrayLike<number>;
  /** Joints [batch, P, T, J, 3] for seeds seed..seed+batch-1 (mod 2^32). */
  run(classId: number, seed: number, batch: number): Promise<Float32Array>;
}

export interface ChosenStep {
  action: number;
  seed: number;
  frames: number;
  /** First output frame of this step's clip (its blend starts here for steps after the first). */
  start: number;
  /** Seam cost of the chosen clip and of candidate 0 (NaN for the first step and pinned seeds). */
  cost: number;
  cost0: number;
  pinned: boolean;
}

export interface SequenceResult {
  motion: Motion;
  steps: ChosenStep[];
  /** Whether every step is in (false for the partial results of onPartial). */
  complete: boolean;
}

export class SequenceError extends Error {
  constructor(message: string) {
    super(message);
    this.name = 'SequenceError';
  }
}

const HIP_LEFT = 12, HIP_RIGHT = 16, SHOULDER_LEFT = 4, SHOULDER_RIGHT = 8;
/** (hip, knee, ankle) of each leg for the foot cleanup. */
const LEGS: ReadonlyArray<readonly [number, number, number]> = [[12, 13, 14], [16, 17, 18]];
const CONTACT_HEIGHT_M = 0.06, CONTACT_STEP_M = 0.02, MIN_CONTACT_RUN = 4, CONTACT_RAMP = 3;
const VELOCITY_WEIGHT = 10;
// Math.hypot is slow in V8; these are the same within an ulp or two
const norm3 = (x: number, y: number, z: number) => Math.sqrt(x * x + y * y + z * z);
const norm2 = (x: number, z: number) => Math.sqrt(x * x + z * z);

// ---------------------------------------------------------------------------------------------
// Text form: "walk:7,bye,bow:*:40"

/** Parse the text form against a model's classes; throws SequenceError naming the bad step. */
export function parseSequence(text: string, classes: ClassMeta[], frames: number, blend = DEFAULT_SEQUENCE_OPTIONS.blend): SequenceStep[] {
  const trimmed = text.trim();
  if (!trimmed) throw new SequenceError('The sequence is empty: add at least one step, e.g. “walk:7,bow”.');
  const parts = trimmed.split(',');
  if (parts.length > MAX_STEPS) throw new SequenceError(`The sequence has ${parts.length} steps; at most ${MAX_STEPS}.`);
  return parts.map((raw, i) => {
    const where = `Step ${i + 1} (“${clip(raw.trim())}”)`;
    const fields = raw.trim().split(':');
    if (fields.length > 3) throw new SequenceError(`${where}: write action[:seed[:frames]].`);
    const [a, s = '', f = ''] = fields.map((x) => x.trim());
    if (!a) throw new SequenceError(`${where}: the action is missing.`);
    const action = findAction(a, classes);
    if (action < 0) {
      const names = classes.map((c) => c.name).join(', ');
      throw new SequenceError(`${where}: unknown action “${clip(a)}”; choose one of: ${names}.`);
    }
    let seed: number | null = null;
    if (s !== '' && s !== '*') {
      if (!/^\d+$/.test(s) || Number(s) > 0xffffffff) throw new SequenceError(`${where}: the seed must be an integer 0 to 4294967295, or * to choose.`);
      seed = Number(s);
    }
    let n: number | null = null;
    if (f !== '') {
      if (!/^\d+$/.test(f)) throw new SequenceError(`${where}: frames must be a whole number.`);
      n = Number(f);
      checkFrames(n, frames, blend, where);
    }
    return { action, seed, frames: n };
  });
}

function checkFrames(n: number, frames: number, blend: number, where: string) {
  if (n < 2 * blend || n > frames) {
    throw new SequenceError(`${where}: frames must be ${2 * blend} to ${frames} (one clip at most; repeat the step for a longer action).`);
  }
}

function findAction(a: string, classes: ClassMeta[]): number {
  const lower = a.toLowerCase();
  const c = classes.find((k) => k.name === a) ?? classes.find((k) => k.name.toLowerCase() === lower)
    ?? classes.find((k) => k.label.toLowerCase() === lower);
  if (c) return c.index;
  if (/^\d+$/.test(a) && Number(a) < classes.length) return Number(a);
  return -1;
}

/** The text form of steps (class names where they are unique and safe, else indices). */
export function formatSequence(steps: SequenceStep[], classes: ClassMeta[]): string {
  return steps.map((s) => {
    const c = classes[s.action];
    const safe = c && !/[,:]/.test(c.name) && !/^\d+$/.test(c.name) && classes.filter((k) => k.name === c.name).length === 1;
    let t = safe ? c.name : String(s.action);
    if (s.seed !== null || s.frames !== null) t += `:${s.seed ?? '*'}`;
    if (s.frames !== null) t += `:${s.frames}`;
    return t;
  }).join(',');
}

/** Output frames of a sequence (before any model run). */
export function sequenceLength(steps: SequenceStep[], frames: number, opts: Pick<SequenceOptions, 'blend' | 'loop' | 'tail'>): number {
  if (!steps.length) return 0;
  const n = steps.reduce((sum, s) => sum + (s.frames ?? frames - opts.tail), 0) - (steps.length - 1) * opts.blend;
  return opts.loop ? n - opts.blend : n;
}

export function checkOptions(o: SequenceOptions, frames = Infinity): void {
  if (!Number.isInteger(o.candidates) || o.candidates < 1 || o.candidates > MAX_CANDIDATES) {
    throw new SequenceError(`Candidates must be 1 to ${MAX_CANDIDATES}, got ${o.candidates}.`);
  }
  if (!Number.isInteger(o.blend) || o.blend < 2 || o.blend > 16) throw new SequenceError(`The blend must be 2 to 16 frames, got ${o.blend}.`);
  if (!Number.isInteger(o.tail) || o.tail < 0 || o.tail > frames - 2 * o.blend) {
    throw new SequenceError(`The tail must be 0 to ${frames - 2 * o.blend} frames, got ${o.tail}.`);
  }
  if (!Number.isInteger(o.seed) || o.seed < 0 || o.seed > 0xffffffff) throw new SequenceError(`The sequence seed must be 0 to 4294967295, got ${o.seed}.`);
}

// ---------------------------------------------------------------------------------------------
// The motion as canonical frames: per frame, for each person, slot 0 = root position and slot
// j > 0 = unit direction from the parent (docs/contract.md, "Canonical skeleton"), float64.

type Frame = Float64Array<ArrayBuffer>;

interface Shape { persons: number; numJoints: number; parents: readonly number[]; fkOrder: number[]; lengths: Float64Array }

function fkOrderOf(parents: readonly number[]): number[] {
  const children = parents.map(() => [] as number[]);
  let root = 0;
  parents.forEach((p, j) => { if (p < 0) root = j; else children[p].push(j); });
  const order = [root];
  for (let k = 0; k < order.length; k++) order.push(...children[order[k]]);
  return order;
}

/** Canonical frames [T] of sample b of a model output [B, P, T, J, 3]. */
function decompose(joints: Float32Array, b: number, frames: number, sh: Shape, used: number): Frame[] {
  const { persons: P, numJoints: J, parents } = sh;
  const out: Frame[] = [];
  for (let t = 0; t < used; t++) {
    const f = new Float64Array(P * J * 3);
    for (let p = 0; p < P; p++) {
      const base = (((b * P + p) * frames + t) * J) * 3;
      for (let j = 0; j < J; j++) {
        const o = (p * J + j) * 3, q = base + j * 3;
        if (parents[j] < 0) { f[o] = joints[q]; f[o + 1] = joints[q + 1]; f[o + 2] = joints[q + 2]; continue; }
        const r = base + parents[j] * 3;
        const dx = joints[q] - joints[r], dy = joints[q + 1] - joints[r + 1], dz = joints[q + 2] - joints[r + 2];
        const n = norm3(dx, dy, dz) || 1;
        f[o] = dx / n; f[o + 1] = dy / n; f[o + 2] = dz / n;
      }
    }
    out.push(f);
  }
  return out;
}

/** Joint positions [P*J*3] of a canonical frame. */
function positions(f: Frame, sh: Shape): Float64Array {
  const { persons: P, numJoints: J, parents, fkOrder, lengths } = sh;
  const x = new Float64Array(P * J * 3);
  for (let p = 0; p < P; p++) {
    for (const j of fkOrder) {
      const o = (p * J + j) * 3;
      if (parents[j] < 0) { x[o] = f[o]; x[o + 1] = f[o + 1]; x[o + 2] = f[o + 2]; continue; }
      const q = (p * J + parents[j]) * 3, L = lengths[j];
      x[o] = x[q] + L * f[o]; x[o + 1] = x[q + 1] + L * f[o + 1]; x[o + 2] = x[q + 2] + L * f[o + 2];
    }
  }
  return x;
}

/** Step 3: horizontal anchor (mean root over frames and persons) and facing yaw of a window. */
function anchorAndFacing(pos: Float64Array[], sh: Shape): { ax: number; az: number; phi: number } {
  const { persons: P, numJoints: J } = sh;
  let ax = 0, az = 0, cx = 0, cz = 0;
  for (const x of pos) {
    for (let p = 0; p < P; p++) { ax += x[p * J * 3]; az += x[p * J * 3 + 2]; }
    cx += x[HIP_LEFT * 3] - x[HIP_RIGHT * 3] + x[SHOULDER_LEFT * 3] - x[SHOULDER_RIGHT * 3];
    cz += x[HIP_LEFT * 3 + 2] - x[HIP_RIGHT * 3 + 2] + x[SHOULDER_LEFT * 3 + 2] - x[SHOULDER_RIGHT * 3 + 2];
  }
  const n = pos.length * P;
  return { ax: ax / n, az: az / n, phi: Math.atan2(-cz, cx) };
}

/** Single-frame anchor (the persons' mean root, horizontal) of a canonical frame. */
function frameAnchor(f: Frame, sh: Shape): [number, number] {
  const { persons: P, numJoints: J } = sh;
  let ax = 0, az = 0;
  for (let p = 0; p < P; p++) { ax += f[p * J * 3]; az += f[p * J * 3 + 2]; }
  return [ax / P, az / P];
}

/** R_y(t) x, about the centre (cx, cz), then + (tx, tz): roots move, directions only turn. */
function transformFrame(f: Frame, sh: Shape, t: number, cx: number, cz: number, tx: number, tz: number): Frame {
  const { persons: P, numJoints: J, parents } = sh;
  const c = Math.cos(t), s = Math.sin(t);
  const g = new Float64Array(f.length);
  for (let p = 0; p < P; p++) {
    for (let j = 0; j < J; j++) {
      const o = (p * J + j) * 3;
      const isRoot = parents[j] < 0;
      const x = isRoot ? f[o] - cx : f[o], z = isRoot ? f[o + 2] - cz : f[o + 2];
      g[o] = x * c + z * s + (isRoot ? tx : 0);
      g[o + 1] = f[o + 1];
      g[o + 2] = -x * s + z * c + (isRoot ? tz : 0);
    }
  }
  return g;
}

/** Step 3's rigid map putting window B onto window A, applied to every frame of a clip. */
function mapClip(clip: Frame[], sh: Shape, a: { ax: number; az: number; phi: number }, b: { ax: number; az: number; phi: number }): Frame[] {
  const t = a.phi - b.phi;
  return clip.map((f) => transformFrame(f, sh, t, b.ax, b.az, a.ax, a.az));
}

/** Step 4's cost between the output's last window and a mapped candidate's first frames. */
function seamCost(outPos: Float64Array[], candPos: Float64Array[], sh: Shape): number {
  const { persons: P, numJoints: J } = sh;
  const B = outPos.length;
  let pose = 0, vel = 0;
  for (let s = 0; s < B; s++) {
    const a = outPos[s], c = candPos[s];
    for (let p = 0; p < P; p++) {
      const r = p * J * 3;
      for (let j = 0; j < J; j++) {
        const o = r + j * 3;
        pose += norm3(a[o] - a[r] - (c[o] - c[r]), a[o + 1] - a[r + 1] - (c[o + 1] - c[r + 1]), a[o + 2] - a[r + 2] - (c[o + 2] - c[r + 2]));
        if (s > 0) {
          const ap = outPos[s - 1], cp = candPos[s - 1];
          vel += norm3(a[o] - ap[o] - (c[o] - cp[o]), a[o + 1] - ap[o + 1] - (c[o + 1] - cp[o + 1]), a[o + 2] - ap[o + 2] - (c[o + 2] - cp[o + 2]));
        }
      }
    }
  }
  // each person's horizontal place about the persons' mean root, per frame (0 for one person)
  let place = 0;
  if (P > 1) {
    for (let s = 0; s < B; s++) {
      const a = outPos[s], c = candPos[s];
      let ax = 0, az = 0, cx = 0, cz = 0;
      for (let p = 0; p < P; p++) { ax += a[p * J * 3]; az += a[p * J * 3 + 2]; cx += c[p * J * 3]; cz += c[p * J * 3 + 2]; }
      ax /= P; az /= P; cx /= P; cz /= P;
      for (let p = 0; p < P; p++) place += norm2(a[p * J * 3] - ax - (c[p * J * 3] - cx), a[p * J * 3 + 2] - az - (c[p * J * 3 + 2] - cz));
    }
  }
  return pose / (B * P * J) + VELOCITY_WEIGHT * vel / ((B - 1) * P * J) + place / (B * P);
}

const smoothstep = (x: number) => x * x * (3 - 2 * x);

function slerpInto(out: Frame, o: number, a: Frame, c: Frame, w: number) {
  const dot = Math.max(-1, Math.min(1, a[o] * c[o] + a[o + 1] * c[o + 1] + a[o + 2] * c[o + 2]));
  const th = Math.acos(dot), s = Math.sin(th);
  let x: number, y: number, z: number;
  if (s < 1e-6) {
    x = (1 - w) * a[o] + w * c[o]; y = (1 - w) * a[o + 1] + w * c[o + 1]; z = (1 - w) * a[o + 2] + w * c[o + 2];
    const n = norm3(x, y, z) || 1;
    x /= n; y /= n; z /= n;
  } else {
    const ka = Math.sin((1 - w) * th) / s, kc = Math.sin(w * th) / s;
    x = ka * a[o] + kc * c[o]; y = ka * a[o + 1] + kc * c[o + 1]; z = ka * a[o + 2] + kc * c[o + 2];
  }
  out[o] = x; out[o + 1] = y; out[o + 2] = z;
}

/** Step 4's blend: the output's last B frames become A → C, then C's frames [B, F) follow. */
function blendOnto(out: Frame[], clip: Frame[], sh: Shape, B: number): void {
  const { persons: P, numJoints: J, parents } = sh;
  const E = out.length;
  for (let s = 0; s < B; s++) {
    const w = smoothstep((s + 1) / (B + 1));
    const a = out[E - B + s], c = clip[s];
    const g = new Float64Array(a.length);
    for (let p = 0; p < P; p++) {
      for (let j = 0; j < J; j++) {
        const o = (p * J + j) * 3;
        if (parents[j] < 0) {
          for (let k = 0; k < 3; k++) g[o + k] = (1 - w) * a[o + k] + w * c[o + k];
        } else slerpInto(g, o, a, c, w);
      }
    }
    out[E - B + s] = g;
  }
  for (let s = B; s < clip.length; s++) out.push(clip[s]);
}

/** Positions of the output's last B frames (window A of a join). */
function windowOf(out: Frame[], B: number, sh: Shape): Float64Array[] {
  return out.slice(out.length - B).map((f) => positions(f, sh));
}

// ---------------------------------------------------------------------------------------------

/** Step 5: horizontal roots minus (frame anchor − frame 0's anchor). */
function inPlace(frames: Frame[], sh: Shape): void {
  const [x0, z0] = frameAnchor(frames[0], sh);
  const { persons: P, numJoints: J } = sh;
  for (const f of frames) {
    const [ax, az] = frameAnchor(f, sh);
    for (let p = 0; p < P; p++) { f[p * J * 3] -= ax - x0; f[p * J * 3 + 2] -= az - z0; }
  }
}

const wrapAngle = (t: number) => {
  let a = t % (2 * Math.PI);
  if (a > Math.PI) a -= 2 * Math.PI;
  else if (a <= -Math.PI) a += 2 * Math.PI;
  return a;
};

/** Step 6: frames [B, N) of the extended motion, with the turn and travel spread over them. */
function closeLoop(ext: Frame[], N: number, B: number, theta: number, sh: Shape): Frame[] {
  const [bx, bz] = frameAnchor(ext[B], sh), [nx, nz] = frameAnchor(ext[N], sh);
  const dx = nx - bx, dz = nz - bz, th = wrapAngle(theta), P = N - B;
  const out: Frame[] = [];
  for (let k = 0; k < P; k++) {
    const f = ext[B + k], frac = k / P;
    const [ax, az] = frameAnchor(f, sh);
    out.push(transformFrame(f, sh, -frac * th, ax, az, ax - frac * dx, az - frac * dz));
  }
  return out;
}

/** Step 7: ankles held still while in contact, legs re-solved by two-bone IK. */
function footCleanup(frames: Frame[], sh: Shape): void {
  const { persons: P, numJoints: J, lengths } = sh;
  const N = frames.length;
  const pos = frames.map((f) => positions(f, sh));
  for (let p = 0; p < P; p++) {
    for (const [hip, knee, ankle] of LEGS) {
      const o = (p * J + ankle) * 3;
      let low = Infinity;
      for (let t = 0; t < N; t++) low = Math.min(low, pos[t][o + 1]);
      const contact = new Array<boolean>(N);
      for (let t = 0; t < N; t++) {
        const a = pos[Math.max(0, t - 1)], c = pos[Math.min(N - 1, t + 1)];
        const span = Math.min(N - 1, t + 1) - Math.max(0, t - 1);
        const step = span > 0 ? norm2(c[o] - a[o], c[o + 2] - a[o + 2]) / span : 0;
        contact[t] = pos[t][o + 1] < low + CONTACT_HEIGHT_M && step < CONTACT_STEP_M;
      }
      // runs of contact, their hold positions, and per frame the winning weight
      const weight = new Float64Array(N), holdX = new Float64Array(N), holdZ = new Float64Array(N);
      for (let t = 0; t < N;) {
        if (!contact[t]) { t++; continue; }
        let t1 = t;
        while (t1 + 1 < N && contact[t1 + 1]) t1++;
        if (t1 - t + 1 >= MIN_CONTACT_RUN) {
          let hx = 0, hz = 0;
          for (let u = t; u <= t1; u++) { hx += pos[u][o]; hz += pos[u][o + 2]; }
          hx /= t1 - t + 1; hz /= t1 - t + 1;
          for (let u = t - CONTACT_RAMP; u <= t1 + CONTACT_RAMP; u++) {
            if (u < 0 || u >= N) continue;
            const k = u < t ? t - u : u > t1 ? u - t1 : 0;
            const w = k === 0 ? 1 : smoothstep((CONTACT_RAMP + 1 - k) / (CONTACT_RAMP + 1));
            if (w > weight[u]) { weight[u] = w; holdX[u] = hx; holdZ[u] = hz; }
          }
        }
        t = t1 + 1;
      }
      const l1 = lengths[knee], l2 = lengths[ankle];
      for (let t = 0; t < N; t++) {
        const w = weight[t];
        if (w <= 0) continue;
        const x = pos[t];
        const h = (p * J + hip) * 3, kn = (p * J + knee) * 3;
        const tx = (1 - w) * x[o] + w * holdX[t], ty = x[o + 1], tz = (1 - w) * x[o + 2] + w * holdZ[t];
        let ex = tx - x[h], ey = ty - x[h + 1], ez = tz - x[h + 2];
        const dist = norm3(ex, ey, ez);
        if (dist < 1e-12) continue;
        ex /= dist; ey /= dist; ez /= dist;
        const d = Math.max(Math.abs(l1 - l2) + 1e-6, Math.min(l1 + l2 - 1e-6, dist));
        const cosA = (l1 * l1 + d * d - l2 * l2) / (2 * l1 * d);
        const sinA = Math.sqrt(Math.max(0, 1 - cosA * cosA));
        let px = x[kn] - x[h], py = x[kn + 1] - x[h + 1], pz = x[kn + 2] - x[h + 2];
        const along = px * ex + py * ey + pz * ez;
        px -= along * ex; py -= along * ey; pz -= along * ez;
        const pn = norm3(px, py, pz);
        let kx = x[kn], ky = x[kn + 1], kz = x[kn + 2];  // a straight leg: the knee stays, the ankle moves
        if (pn >= 1e-9) {
          px /= pn; py /= pn; pz /= pn;
          kx = x[h] + l1 * (cosA * ex + sinA * px); ky = x[h + 1] + l1 * (cosA * ey + sinA * py); kz = x[h + 2] + l1 * (cosA * ez + sinA * pz);
        }
        const axp = x[h] + d * ex, ayp = x[h + 1] + d * ey, azp = x[h + 2] + d * ez;
        const f = frames[t];
        const ku = (p * J + knee) * 3, au = (p * J + ankle) * 3;
        const kl = norm3(kx - x[h], ky - x[h + 1], kz - x[h + 2]) || 1;
        f[ku] = (kx - x[h]) / kl; f[ku + 1] = (ky - x[h + 1]) / kl; f[ku + 2] = (kz - x[h + 2]) / kl;
        const an = norm3(axp - kx, ayp - ky, azp - kz) || 1;
        f[au] = (axp - kx) / an; f[au + 1] = (ayp - ky) / an; f[au + 2] = (azp - kz) / an;
      }
      // later legs and persons see the updated frames
      for (let t = 0; t < N; t++) if (weight[t] > 0) pos[t] = positions(frames[t], sh);
    }
  }
}

function toMotion(frames: Frame[], sh: Shape, fps: number, classId: number, seed: number): Motion {
  const { persons: P, numJoints: J } = sh;
  const N = frames.length;
  const joints = new Float32Array(P * N * J * 3);
  frames.forEach((f, t) => {
    const x = positions(f, sh);
    for (let p = 0; p < P; p++) joints.set(x.subarray(p * J * 3, (p + 1) * J * 3), ((p * N + t) * J) * 3);
  });
  return { joints, batch: 1, persons: P, frames: N, numJoints: J, fps, classId, seeds: [seed] };
}

/** The finishing passes (steps 5 to 7) and FK, on a copy. */
function finish(ext: Frame[], N: number, loopTheta: number | null, sh: Shape, opts: SequenceOptions): Frame[] {
  let frames: Frame[] = ext.map((f) => f.slice());
  if (opts.inPlace) inPlace(frames, sh);
  if (loopTheta !== null) frames = closeLoop(frames, N, opts.blend, loopTheta, sh);
  if (opts.footCleanup) footCleanup(frames, sh);
  return frames;
}

export interface ComposeHooks {
  /** The sequence so far, each time a step is in (not for the last: that is the result). */
  onPartial?(r: SequenceResult): void;
  signal?: AbortSignal;
}

/**
 * Compose a sequence (docs/contract.md, "Sequences"). All model runs are requested at once (the
 * model serialises them), and each step is joined as soon as its run is back, so the first
 * steps can play while later ones are still being generated.
 */
export async function composeSequence(model: SequenceModel, steps: SequenceStep[], opts: SequenceOptions, hooks: ComposeHooks = {}): Promise<SequenceResult> {
  checkOptions(opts, model.frames);
  if (!steps.length) throw new SequenceError('The sequence is empty: add at least one step.');
  const B = opts.blend, T = model.frames;
  steps.forEach((s, i) => {
    if (s.action < 0 || !Number.isInteger(s.action)) throw new SequenceError(`Step ${i + 1}: unknown action ${s.action}.`);
    if (s.frames !== null) checkFrames(s.frames, T, B, `Step ${i + 1}`);
    if (s.seed !== null && !(Number.isInteger(s.seed) && s.seed >= 0 && s.seed <= 0xffffffff)) {
      throw new SequenceError(`Step ${i + 1}: the seed must be 0 to 4294967295.`);
    }
  });
  const sh: Shape = {
    persons: model.persons, numJoints: model.numJoints, parents: model.parents,
    fkOrder: fkOrderOf(model.parents), lengths: Float64Array.from(model.limbLengths as ArrayLike<number>),
  };
  // one run per step: a pinned seed or step 0 → 1 clip; an unpinned later step → K candidates
  const plan = steps.map((s, i) => {
    const pinned = s.seed !== null;
    const seed = pinned ? s.seed! : i === 0 ? opts.seed >>> 0 : (opts.seed + 16 * i) >>> 0;
    return { seed, batch: pinned || i === 0 ? 1 : opts.candidates, pinned };
  });
  const runs = plan.map((p, i) => model.run(steps[i].action, p.seed, p.batch));
  for (const r of runs) r.catch(() => {});  // failures surface when awaited, in order
  const out: Frame[] = [];
  const chosen: ChosenStep[] = [];
  let first: Frame[] = [];
  const firstSeed = plan[0].seed;
  for (let i = 0; i < steps.length; i++) {
    const joints = await runs[i];
    if (hooks.signal?.aborted) throw new SequenceError('The sequence was replaced by a newer one.');
    const F = steps[i].frames ?? T - opts.tail;
    const { seed, batch, pinned } = plan[i];
    if (i === 0) {
      first = decompose(joints, 0, T, sh, F);
      out.push(...first.map((f) => f.slice()));
      chosen.push({ action: steps[0].action, seed, frames: F, start: 0, cost: NaN, cost0: NaN, pinned });
    } else {
      const start = out.length - B;
      const winA = windowOf(out, B, sh);
      const a = anchorAndFacing(winA, sh);
      // score each candidate on its first B frames only; map the whole clip of the winner
      let bestCost = Infinity, bestK = 0, cost0 = NaN;
      for (let k = 0; k < batch && !pinned; k++) {
        const head = decompose(joints, k, T, sh, B);
        const mapped = mapClip(head, sh, a, anchorAndFacing(head.map((f) => positions(f, sh)), sh));
        const cost = seamCost(winA, mapped.map((f) => positions(f, sh)), sh);
        if (k === 0) cost0 = cost;
        if (cost < bestCost) { bestCost = cost; bestK = k; }
      }
      if (pinned) bestCost = NaN;
      const clip = decompose(joints, bestK, T, sh, F);
      const best = mapClip(clip, sh, a, anchorAndFacing(clip.slice(0, B).map((f) => positions(f, sh)), sh));
      blendOnto(out, best, sh, B);
      chosen.push({ action: steps[i].action, seed: (seed + bestK) >>> 0, frames: F, start, cost: bestCost, cost0, pinned });
    }
    if (hooks.onPartial && i < steps.length - 1) {
      const partial = finish(out, out.length, null, sh, { ...opts, footCleanup: false });
      hooks.onPartial({ motion: toMotion(partial, sh, model.fps, steps[0].action, firstSeed), steps: chosen.slice(), complete: false });
    }
  }
  const N = out.length;
  let theta: number | null = null;
  if (opts.loop) {
    const a = anchorAndFacing(windowOf(out, B, sh), sh);
    const b = anchorAndFacing(first.slice(0, B).map((f) => positions(f, sh)), sh);
    theta = a.phi - b.phi;
    blendOnto(out, mapClip(first, sh, a, b), sh, B);
  }
  const frames = finish(out, N, theta, sh, opts);
  // with loop the output starts B frames into the first clip
  if (opts.loop) for (const c of chosen) c.start = Math.max(0, c.start - B);
  return { motion: toMotion(frames, sh, model.fps, steps[0].action, firstSeed), steps: chosen, complete: true };
}

/** A loaded model (ActFormerModel or anything with its generate) as the composer's model. */
export function sequenceModel(m: {
  meta: { persons: number; frames: number; fps: number; limb_lengths: number[] };
  skeleton: { parents: number[] };
  generate(classId: number, seed: number, batch?: number): Promise<{ motion: Motion }>;
}): SequenceModel {
  return {
    persons: m.meta.persons, frames: m.meta.frames, fps: m.meta.fps, numJoints: m.skeleton.parents.length,
    parents: m.skeleton.parents, limbLengths: m.meta.limb_lengths,
    run: async (classId, seed, batch) => (await m.generate(classId, seed, batch)).motion.joints,
  };
}

function clip(s: string, n = 30): string {
  return s.length > n ? `${s.slice(0, n)}…` : s;
}
