/**
 * The canonical NTU RGB+D (Kinect v2) 25-joint skeleton, in the index order of
 * export/actformer/skeleton.py. Metres, Y up, 30 fps. Per-model copies come from the metadata JSON.
 */

export const NTU_JOINT_NAMES = [
  'SpineBase', 'SpineMid', 'Neck', 'Head',
  'ShoulderLeft', 'ElbowLeft', 'WristLeft', 'HandLeft',
  'ShoulderRight', 'ElbowRight', 'WristRight', 'HandRight',
  'HipLeft', 'KneeLeft', 'AnkleLeft', 'FootLeft',
  'HipRight', 'KneeRight', 'AnkleRight', 'FootRight',
  'SpineShoulder', 'HandTipLeft', 'ThumbLeft', 'HandTipRight', 'ThumbRight',
] as const;

/** (parent, child) limbs in the ActFormer/NTU preprocessing order. */
export const NTU_LIMBS: ReadonlyArray<readonly [number, number]> = [
  [2, 3], [20, 2], [20, 8], [8, 9], [9, 10], [10, 11], [11, 23], [11, 24], [1, 20], [0, 1],
  [0, 16], [16, 17], [17, 18], [18, 19], [0, 12], [12, 13], [13, 14], [14, 15], [20, 4],
  [4, 5], [5, 6], [6, 7], [7, 21], [7, 22],
];

export const NTU_PARENTS: readonly number[] = (() => {
  const p = new Array<number>(25).fill(-1);
  for (const [a, c] of NTU_LIMBS) p[c] = a;
  return p;
})();


export type Side = 'left' | 'right' | 'center';

export interface JointMeta { index: number; name: string; parent: number }

/** A skeleton as the renderer and exporters use it. */
export interface Skeleton {
  names: string[];
  parents: number[];
  /** Drawing edges (parent, child): one per non-root joint. */
  edges: [number, number][];
  /** Joints ordered parents-before-children (for forward kinematics and rigs). */
  fkOrder: number[];
  children: number[][];
  side: Side[];
  root: number;
}

/** Build a Skeleton from the metadata's `joints` list (falls back to NTU-25 when absent). */
export function skeletonFromMeta(joints?: JointMeta[]): Skeleton {
  const list: JointMeta[] = joints?.length
    ? [...joints].sort((a, b) => a.index - b.index)
    : NTU_JOINT_NAMES.map((name, index) => ({ index, name, parent: NTU_PARENTS[index] }));
  list.forEach((j, i) => {
    if (j.index !== i) throw new Error(`joint indices must be 0..J-1, got ${j.index} at ${i}`);
  });
  const names = list.map((j) => j.name);
  const parents = list.map((j) => j.parent);
  const n = names.length;
  const roots = parents.flatMap((p, i) => (p < 0 ? [i] : []));
  if (roots.length !== 1) throw new Error(`skeleton must have exactly one root, found ${roots.length}`);
  parents.forEach((p, i) => {
    if (p >= n || p === i) throw new Error(`joint ${i} has invalid parent ${p}`);
  });
  const children = names.map(() => [] as number[]);
  parents.forEach((p, i) => { if (p >= 0) children[p].push(i); });
  const fkOrder = [roots[0]];
  for (let k = 0; k < fkOrder.length; k++) fkOrder.push(...children[fkOrder[k]]);
  if (fkOrder.length !== n) throw new Error('skeleton parents contain a cycle');
  const edges = fkOrder.slice(1).map((c) => [parents[c], c] as [number, number]);
  const side = names.map((s): Side => (/left/i.test(s) ? 'left' : /right/i.test(s) ? 'right' : 'center'));
  return { names, parents, edges, fkOrder, children, side, root: roots[0] };
}

export const NTU_SKELETON: Skeleton = skeletonFromMeta();

/** Colours of persons 1, 2, … in the view and in the GLB export (cycled beyond five). */
export const PERSON_COLOURS: readonly string[] = ['#3d8bfd', '#ff8c42', '#2fbf71', '#b07cff', '#f2c230'];

/** What a joint is, from its name: every drawing and rig value below is looked up by kind. */
export type JointKind =
  | 'head' | 'neck' | 'spine' | 'hip' | 'tip' | 'thumb' | 'hand' | 'wrist'
  | 'foot' | 'ankle' | 'knee' | 'shoulder' | 'elbow' | 'other';

// First match wins: SpineShoulder is spine, HandTipLeft a tip; rig helpers named
// "<Parent>_to_<Child>" take the kind of the first part that matches.
const KIND_PATTERNS: ReadonlyArray<readonly [JointKind, RegExp]> = [
  ['neck', /neck/], ['spine', /spine/], ['hip', /hip/], ['tip', /tip/], ['thumb', /thumb/],
  ['hand', /hand/], ['wrist', /wrist/], ['foot', /foot/], ['ankle', /ankle/], ['knee', /knee/],
  ['shoulder', /shoulder/], ['elbow', /elbow/],
];

export function jointKind(name: string): JointKind {
  const n = name.toLowerCase();
  if (n === 'head') return 'head';
  return KIND_PATTERNS.find(([, re]) => re.test(n))?.[0] ?? 'other';
}

/**
 * Per kind: the view's joint sphere and limb radius, the GLB figure's joint sphere and limb
 * radius (metres, the limb is the one ending at the joint), and the T-pose rest direction from
 * the parent used by the BVH/GLB rig, with x = +1 on the left side and −1 on the right
 * (`sided`: only off-centre joints point sideways, centre ones point up).
 */
export interface JointStyle {
  viewJoint: number; viewLimb: number;
  glbJoint: number; glbLimb: number;
  rest: readonly [number, number, number];
  sided?: boolean;
}

const UP = [0, 1, 0] as const;
const SIDEWAYS = [1, 0, 0] as const;

export const JOINT_STYLES: Readonly<Record<JointKind, JointStyle>> = {
  head: { viewJoint: 0.105, viewLimb: 0.045, glbJoint: 0.1, glbLimb: 0.045, rest: UP },
  neck: { viewJoint: 0.045, viewLimb: 0.045, glbJoint: 0.04, glbLimb: 0.045, rest: UP },
  spine: { viewJoint: 0.06, viewLimb: 0.058, glbJoint: 0.05, glbLimb: 0.045, rest: UP },
  hip: { viewJoint: 0.055, viewLimb: 0.05, glbJoint: 0.05, glbLimb: 0.028, rest: [1, -0.35, 0] },
  tip: { viewJoint: 0.014, viewLimb: 0.012, glbJoint: 0.012, glbLimb: 0.01, rest: SIDEWAYS, sided: true },
  thumb: { viewJoint: 0.014, viewLimb: 0.012, glbJoint: 0.012, glbLimb: 0.01, rest: [0.6, 0, 0.8] },
  hand: { viewJoint: 0.03, viewLimb: 0.022, glbJoint: 0.028, glbLimb: 0.028, rest: SIDEWAYS, sided: true },
  wrist: { viewJoint: 0.03, viewLimb: 0.026, glbJoint: 0.028, glbLimb: 0.028, rest: SIDEWAYS, sided: true },
  foot: { viewJoint: 0.035, viewLimb: 0.03, glbJoint: 0.04, glbLimb: 0.028, rest: [0, -0.2, 1] },
  ankle: { viewJoint: 0.038, viewLimb: 0.033, glbJoint: 0.04, glbLimb: 0.028, rest: [0, -1, 0] },
  knee: { viewJoint: 0.048, viewLimb: 0.045, glbJoint: 0.04, glbLimb: 0.028, rest: [0, -1, 0] },
  shoulder: { viewJoint: 0.05, viewLimb: 0.04, glbJoint: 0.04, glbLimb: 0.028, rest: SIDEWAYS, sided: true },
  elbow: { viewJoint: 0.04, viewLimb: 0.035, glbJoint: 0.04, glbLimb: 0.028, rest: SIDEWAYS, sided: true },
  other: { viewJoint: 0.042, viewLimb: 0.032, glbJoint: 0.04, glbLimb: 0.028, rest: SIDEWAYS, sided: true },
};

/** The style of joint j of a skeleton. */
export function jointStyle(sk: Pick<Skeleton, 'names'>, j: number): JointStyle {
  return JOINT_STYLES[jointKind(sk.names[j])];
}

/** T-pose rest direction (unit, from the parent) of joint j: up for the root. */
export function restDirection(sk: Skeleton, j: number): [number, number, number] {
  if (sk.parents[j] < 0) return [0, 1, 0];
  const sx = sk.side[j] === 'left' ? 1 : sk.side[j] === 'right' ? -1 : 0;
  const style = jointStyle(sk, j);
  if (style.sided && sx === 0) return [0, 1, 0];
  const [x, y, z] = style.rest;
  const n = Math.hypot(x * sx, y, z);
  return [(x * sx) / n, y / n, z / n];
}

/**
 * Motion of a batch: joints [B, P, T, J, 3] (float32, metres, Y up), as the model outputs it.
 */
export interface Motion {
  joints: Float32Array;
  batch: number;
  persons: number;
  frames: number;
  numJoints: number;
  fps: number;
  classId: number;
  /** Seed of each sample b (seed + b mod 2^32). */
  seeds: number[];
}

/** Offset into Motion.joints of joint j of person p at frame t of sample b. */
export function jointOffset(m: Pick<Motion, 'persons' | 'frames' | 'numJoints'>, b: number, p: number, t: number, j: number): number {
  return ((((b * m.persons + p) * m.frames + t) * m.numJoints) + j) * 3;
}

/** Joints of one sample [P, T, J, 3] as a view (no copy). */
export function sampleView(m: Motion, b: number): Float32Array {
  const n = m.persons * m.frames * m.numJoints * 3;
  return m.joints.subarray(b * n, (b + 1) * n);
}

/** One sample as its own Motion (copy). */
export function sliceSample(m: Motion, b: number): Motion {
  return { ...m, joints: sampleView(m, b).slice(), batch: 1, seeds: [m.seeds[b]] };
}

/** Bone lengths of every (b, p, t) as a Float64Array [B*P*T, J] (entry for the root is 0). */
export function boneLengths(m: Motion, parents: readonly number[]): Float64Array {
  const J = m.numJoints;
  const n = m.batch * m.persons * m.frames;
  const out = new Float64Array(n * J);
  for (let f = 0; f < n; f++) {
    const base = f * J * 3;
    for (let j = 0; j < J; j++) {
      const p = parents[j];
      if (p < 0) continue;
      const dx = m.joints[base + j * 3] - m.joints[base + p * 3];
      const dy = m.joints[base + j * 3 + 1] - m.joints[base + p * 3 + 1];
      const dz = m.joints[base + j * 3 + 2] - m.joints[base + p * 3 + 2];
      out[f * J + j] = Math.hypot(dx, dy, dz);
    }
  }
  return out;
}

/** True when every value is finite. */
export function allFinite(a: ArrayLike<number>): boolean {
  for (let i = 0; i < a.length; i++) if (!Number.isFinite(a[i])) return false;
  return true;
}
