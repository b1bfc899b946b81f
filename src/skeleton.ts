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

export const NUM_JOINTS = 25;
export const FOOT_JOINTS = [14, 15, 18, 19] as const;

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
  const list: JointMeta[] = joints && joints.length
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

export interface Bounds { min: [number, number, number]; max: [number, number, number] }

/** Axis-aligned bounds of joints over all frames of sample b (all samples when b is omitted). */
export function motionBounds(m: Motion, b?: number): Bounds {
  const data = b === undefined ? m.joints : sampleView(m, b);
  const min: [number, number, number] = [Infinity, Infinity, Infinity];
  const max: [number, number, number] = [-Infinity, -Infinity, -Infinity];
  for (let i = 0; i < data.length; i += 3) {
    for (let k = 0; k < 3; k++) {
      const v = data[i + k];
      if (v < min[k]) min[k] = v;
      if (v > max[k]) max[k] = v;
    }
  }
  return { min, max };
}

/** True when every value is finite. */
export function allFinite(a: ArrayLike<number>): boolean {
  for (let i = 0; i < a.length; i++) if (!Number.isFinite(a[i])) return false;
  return true;
}
