/**
 * Downloads of generated motion:
 *  - JSON: joint positions [P][T][J][3] + skeleton + provenance;
 *  - BVH: one file per person, joint rotations derived from positions (exact: re-reading the BVH
 *    reproduces every joint position);
 *  - glTF binary (.glb): a skinned stick figure per person with a skeleton animation;
 *  - NPY: float32 joints [P, T, J, 3] (or [B, P, T, J, 3]).
 *
 * Rig: the BVH/glTF hierarchy follows the model's parents. A rotation can aim only one child bone
 * exactly, so each extra child of a branching joint hangs from a zero-length helper joint named
 * `<Parent>_to_<Child>` whose own rotation aims that child (SpineBase → hips, SpineShoulder →
 * shoulders, Hand → thumb). The rest pose is a T-pose facing +Z with the person's left on +X.
 */
import * as THREE from 'three';
import {
  JOINT_STYLES, jointKind, jointOffset, PERSON_COLOURS, restDirection, sliceSample, type Motion, type Skeleton,
} from './skeleton';

export interface ExportContext {
  modelId: string;
  modelTitle?: string;
  className?: string;
  classLabel?: string;
  skeleton: Skeleton;
  limbLengths?: number[];
  attribution?: string;
  /** Set when the motion is a composed sequence: its text, options and chosen steps. */
  sequence?: MotionJson['sequence'];
}

// ------------------------------------------------------------------------------------------------
// JSON

export interface MotionJson {
  format: 'actformer-motion';
  version: 1;
  model: string;
  model_title?: string;
  class_id: number;
  class_name?: string;
  class_label?: string;
  seed: number;
  fps: number;
  frames: number;
  persons: number;
  units: 'm';
  up: 'y';
  joint_names: string[];
  parents: number[];
  limb_lengths?: number[];
  attribution?: string;
  /** A composed sequence: its text form, options and the steps as chosen (start = first frame). */
  sequence?: {
    text: string;
    options: object;
    steps: { class_id: number; class_name?: string; seed: number; frames: number; start: number; pinned: boolean }[];
  };
  /** [P][T][J][3] */
  joints: number[][][][];
}

/** JSON of one sample (default the first) of a motion. */
export function motionToJson(motion: Motion, ctx: ExportContext, sample = 0): string {
  const m = motion.batch > 1 ? sliceSample(motion, sample) : motion;
  const joints: number[][][][] = [];
  for (let p = 0; p < m.persons; p++) {
    const person: number[][][] = [];
    for (let t = 0; t < m.frames; t++) {
      const frame: number[][] = [];
      for (let j = 0; j < m.numJoints; j++) {
        const o = jointOffset(m, 0, p, t, j);
        frame.push([round6(m.joints[o]), round6(m.joints[o + 1]), round6(m.joints[o + 2])]);
      }
      person.push(frame);
    }
    joints.push(person);
  }
  const doc: MotionJson = {
    format: 'actformer-motion', version: 1, model: ctx.modelId, model_title: ctx.modelTitle,
    class_id: m.classId, class_name: ctx.className, class_label: ctx.classLabel, seed: m.seeds[0],
    fps: m.fps, frames: m.frames, persons: m.persons, units: 'm', up: 'y',
    joint_names: ctx.skeleton.names, parents: ctx.skeleton.parents, limb_lengths: ctx.limbLengths,
    attribution: ctx.attribution, ...(ctx.sequence ? { sequence: ctx.sequence } : {}), joints,
  };
  return JSON.stringify(doc);
}

function round6(x: number): number {
  return Math.round(x * 1e6) / 1e6;
}

// ------------------------------------------------------------------------------------------------
// NPY

/** NPY v1.0 bytes of a float32 array with the given shape (C order, little-endian). */
export function npyBytes(data: Float32Array, shape: number[]): Uint8Array {
  const count = shape.reduce((a, b) => a * b, 1);
  if (count !== data.length) throw new Error(`shape [${shape}] holds ${count} values, data has ${data.length}`);
  const shapeText = shape.length === 1 ? `(${shape[0]},)` : `(${shape.join(', ')})`;
  let header = `{'descr': '<f4', 'fortran_order': False, 'shape': ${shapeText}, }`;
  const pre = 10; // magic(6) + version(2) + header length(2)
  const total = Math.ceil((pre + header.length + 1) / 64) * 64;
  header = `${header.padEnd(total - pre - 1, ' ')}\n`;
  const out = new Uint8Array(total + data.length * 4);
  out.set([0x93, 0x4e, 0x55, 0x4d, 0x50, 0x59, 1, 0]);
  new DataView(out.buffer).setUint16(8, header.length, true);
  for (let i = 0; i < header.length; i++) out[pre + i] = header.charCodeAt(i);
  const body = new DataView(out.buffer, total);
  for (let i = 0; i < data.length; i++) body.setFloat32(i * 4, data[i], true);
  return out;
}

/** NPY of one sample [P, T, J, 3] (sample given) or of the whole batch [B, P, T, J, 3]. */
export function motionToNpy(motion: Motion, sample?: number): Uint8Array {
  const { batch, persons, frames, numJoints } = motion;
  if (sample === undefined && batch > 1) return npyBytes(motion.joints, [batch, persons, frames, numJoints, 3]);
  const m = batch > 1 ? sliceSample(motion, sample ?? 0) : motion;
  return npyBytes(m.joints, [persons, frames, numJoints, 3]);
}

/** Parse NPY bytes (float32/float64, little-endian, C order) → data + shape. For tests and tools. */
export function parseNpy(bytes: Uint8Array): { data: Float32Array | Float64Array; shape: number[] } {
  if (bytes[0] !== 0x93 || String.fromCharCode(...bytes.subarray(1, 6)) !== 'NUMPY') throw new Error('not an NPY file');
  const major = bytes[6];
  const dv = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const hlen = major === 1 ? dv.getUint16(8, true) : dv.getUint32(8, true);
  const start = major === 1 ? 10 : 12;
  const header = new TextDecoder().decode(bytes.subarray(start, start + hlen));
  const descr = /'descr':\s*'([^']+)'/.exec(header)?.[1];
  const fortran = /'fortran_order':\s*(True|False)/.exec(header)?.[1];
  const shapeText = /'shape':\s*\(([^)]*)\)/.exec(header)?.[1];
  if (!descr || !fortran || shapeText === undefined) throw new Error(`bad NPY header: ${header}`);
  if (fortran === 'True') throw new Error('Fortran order is not supported');
  const shape = shapeText.split(',').map((s) => s.trim()).filter(Boolean).map(Number);
  const n = shape.reduce((a, b) => a * b, 1);
  const off = start + hlen;
  if (descr === '<f4') {
    const data = new Float32Array(n);
    for (let i = 0; i < n; i++) data[i] = dv.getFloat32(off + i * 4, true);
    return { data, shape };
  }
  if (descr === '<f8') {
    const data = new Float64Array(n);
    for (let i = 0; i < n; i++) data[i] = dv.getFloat64(off + i * 8, true);
    return { data, shape };
  }
  throw new Error(`unsupported NPY dtype ${descr}`);
}

// ------------------------------------------------------------------------------------------------
// Rig: hierarchy with rest offsets + per-frame local rotations derived from joint positions

export interface RigJoint {
  name: string;
  /** The skeleton's own name of this joint (helpers: "<Parent>_to_<Child>"), whatever `name` is. */
  sourceName: string;
  parent: number; // rig index, -1 for the root
  /** Skeleton joint this rig joint sits on (helpers sit on their branching parent). */
  joint: number;
  helper: boolean;
  /** Rest offset from the parent rig joint (metres). */
  offset: THREE.Vector3;
  children: number[];
  /** Skeleton joint whose direction this rig joint's rotation aims (-1: none / root frame). */
  aims: number;
  /** Rest direction (unit) of the aimed bone, or of this bone for leaves (end sites). */
  restDir: THREE.Vector3;
}

export interface Rig {
  joints: RigJoint[];
  frames: number;
  fps: number;
  /** Root position per frame [T, 3] (metres). */
  rootPosition: Float64Array;
  /** Local rotation per frame and rig joint, quaternions [T, R, 4] (x, y, z, w). */
  local: Float64Array;
}

/** T-pose rest direction (unit, from the parent) of skeleton joint j (src/skeleton.ts JOINT_STYLES). */
function restVector(sk: Skeleton, j: number): THREE.Vector3 {
  return new THREE.Vector3(...restDirection(sk, j));
}

/** Which child of a branching joint keeps the direct link (the rest get helpers). */
function primaryChild(sk: Skeleton, j: number): number {
  const ch = sk.children[j];
  const centre = ch.find((c) => sk.side[c] === 'center');
  if (centre !== undefined) return centre;
  const tip = ch.find((c) => jointKind(sk.names[c]) === 'tip');
  return tip ?? ch[0];
}

/**
 * Bone names a humanoid retargeter maps on its own (Mixamo's, as Blender, Unity's Humanoid and
 * Unreal's IK retargeter read them), for the NTU-25 joints and the rig's branch helpers: the
 * clavicles are the helpers from SpineShoulder to the shoulders, the hip helpers take the CMU
 * BVH names. The rest pose is the rig's T-pose either way (facing +Z, left arm along +X, Y up).
 */
export const MIXAMO_NAMES: Readonly<Record<string, string>> = {
  SpineBase: 'Hips', SpineMid: 'Spine', SpineShoulder: 'Spine1', Neck: 'Neck', Head: 'Head',
  SpineShoulder_to_ShoulderLeft: 'LeftShoulder', ShoulderLeft: 'LeftArm', ElbowLeft: 'LeftForeArm', WristLeft: 'LeftHand',
  HandLeft: 'LeftHandMiddle1', HandTipLeft: 'LeftHandMiddle4', HandLeft_to_ThumbLeft: 'LeftHandThumb1', ThumbLeft: 'LeftHandThumb4',
  SpineShoulder_to_ShoulderRight: 'RightShoulder', ShoulderRight: 'RightArm', ElbowRight: 'RightForeArm', WristRight: 'RightHand',
  HandRight: 'RightHandMiddle1', HandTipRight: 'RightHandMiddle4', HandRight_to_ThumbRight: 'RightHandThumb1', ThumbRight: 'RightHandThumb4',
  SpineBase_to_HipLeft: 'LHipJoint', HipLeft: 'LeftUpLeg', KneeLeft: 'LeftLeg', AnkleLeft: 'LeftFoot', FootLeft: 'LeftToeBase',
  SpineBase_to_HipRight: 'RHipJoint', HipRight: 'RightUpLeg', KneeRight: 'RightLeg', AnkleRight: 'RightFoot', FootRight: 'RightToeBase',
};

/** How rig joints are named: the skeleton's own names, or Mixamo's (MIXAMO_NAMES). */
export type RigNaming = 'skeleton' | 'mixamo';

/** Build the rig hierarchy for a skeleton with limb lengths (metres). */
export function buildRigHierarchy(sk: Skeleton, lengths: ArrayLike<number>, naming: RigNaming = 'skeleton'): RigJoint[] {
  const rename = (n: string) => (naming === 'mixamo' ? MIXAMO_NAMES[n] ?? n : n);
  const rig: RigJoint[] = [];
  const rigOf = new Array<number>(sk.names.length).fill(-1);
  const add = (j: RigJoint) => { rig.push(j); if (j.parent >= 0) rig[j.parent].children.push(rig.length - 1); return rig.length - 1; };
  const visit = (j: number, rigParent: number) => {
    const p = sk.parents[j];
    const offset = p < 0 ? new THREE.Vector3() : restVector(sk, j).multiplyScalar(lengths[j]);
    const me = add({
      name: rename(sk.names[j]), sourceName: sk.names[j], parent: rigParent, joint: j, helper: false, offset, children: [],
      aims: -1, restDir: restVector(sk, j),
    });
    rigOf[j] = me;
    const kids = sk.children[j];
    if (kids.length === 0) return;
    const primary = primaryChild(sk, j);
    if (p >= 0) { rig[me].aims = primary; rig[me].restDir = restVector(sk, primary); }
    visit(primary, me);
    for (const c of kids) {
      if (c === primary) continue;
      const helper = `${sk.names[j]}_to_${sk.names[c]}`;
      const h = add({
        name: rename(helper), sourceName: helper, parent: me, joint: j, helper: true,
        offset: new THREE.Vector3(), children: [], aims: c, restDir: restVector(sk, c),
      });
      visit(c, h);
    }
  };
  visit(sk.root, -1);
  return rig;
}

/**
 * Rig of one person of one sample: rest offsets from the bone lengths measured on this motion
 * (their mean over frames; or `limbLengths` when given), rotations aiming every bone at the
 * generated joint positions — directions are exact, positions as exact as the bones are rigid.
 */
export function buildRig(
  motion: Motion, sk: Skeleton, person: number, sample = 0, limbLengths?: ArrayLike<number>, naming: RigNaming = 'skeleton',
): Rig {
  const J = motion.numJoints, T = motion.frames;
  const pos = (t: number, j: number, out: THREE.Vector3) => {
    const o = jointOffset(motion, sample, person, t, j);
    return out.set(motion.joints[o], motion.joints[o + 1], motion.joints[o + 2]);
  };
  const lengths = new Float64Array(J);
  const a = new THREE.Vector3(), b = new THREE.Vector3();
  for (let j = 0; j < J; j++) {
    if (sk.parents[j] < 0) continue;
    if (limbLengths && limbLengths[j] > 0) { lengths[j] = limbLengths[j]; continue; }
    let s = 0;
    for (let t = 0; t < T; t++) s += pos(t, j, a).distanceTo(pos(t, sk.parents[j], b));
    lengths[j] = s / T;
  }
  const rig = buildRigHierarchy(sk, lengths, naming);
  const R = rig.length;
  const rootPosition = new Float64Array(T * 3);
  const local = new Float64Array(T * R * 4);
  const global = rig.map(() => new THREE.Quaternion());
  const names = sk.names.map((n) => n.toLowerCase());
  const find = (n: string) => names.indexOf(n);
  const lat = [[find('hipleft'), find('hipright')], [find('shoulderleft'), find('shoulderright')]].filter(([x, y]) => x >= 0 && y >= 0);
  const up = new THREE.Vector3(), side = new THREE.Vector3(), fwd = new THREE.Vector3();
  const cur = new THREE.Vector3(), restW = new THREE.Vector3(), swing = new THREE.Quaternion(), inv = new THREE.Quaternion();
  const basis = new THREE.Matrix4();
  for (let t = 0; t < T; t++) {
    const root = rig[0];
    pos(t, root.joint, a);
    rootPosition.set([a.x, a.y, a.z], t * 3);
    // Root frame: up along the spine's first bone, side from hips (+ shoulders), forward = side × up.
    const primary = rig[root.children[0]]?.joint ?? -1;
    if (primary >= 0) up.subVectors(pos(t, primary, b), a).normalize(); else up.set(0, 1, 0);
    side.set(0, 0, 0);
    for (const [l, r] of lat) side.add(pos(t, l, cur).sub(pos(t, r, restW)));
    side.addScaledVector(up, -side.dot(up));
    if (side.lengthSq() < 1e-12) side.set(1, 0, 0).addScaledVector(up, -up.x);
    side.normalize();
    fwd.crossVectors(side, up).normalize();
    // Rest frame is (x = side, y = up, z = forward); the rest spine direction is +Y.
    basis.makeBasis(side, up, fwd);
    global[0].setFromRotationMatrix(basis);
    for (let r = 1; r < R; r++) {
      const rj = rig[r];
      const parentG = global[rj.parent];
      if (rj.aims < 0) { global[r].copy(parentG); continue; }
      // Minimal (twist-free) rotation taking the rest bone, as the parent carries it, onto the
      // generated bone direction.
      restW.copy(rj.restDir).applyQuaternion(parentG);
      cur.subVectors(pos(t, rj.aims, a), pos(t, rj.joint, b));
      if (cur.lengthSq() < 1e-16) { global[r].copy(parentG); continue; }
      cur.normalize();
      swing.setFromUnitVectors(restW, cur);
      global[r].multiplyQuaternions(swing, parentG);
    }
    for (let r = 0; r < R; r++) {
      const l = rig[r].parent < 0 ? global[r].clone() : inv.copy(global[rig[r].parent]).invert().multiply(global[r]);
      l.normalize();
      local.set([l.x, l.y, l.z, l.w], (t * R + r) * 4);
    }
  }
  return { joints: rig, frames: T, fps: motion.fps, rootPosition, local };
}

/** World positions of every rig joint at frame t from a rig (forward kinematics; for tests). */
export function rigPositions(rig: Rig, t: number): THREE.Vector3[] {
  const R = rig.joints.length;
  const g: THREE.Quaternion[] = [];
  const p: THREE.Vector3[] = [];
  for (let r = 0; r < R; r++) {
    const o = (t * R + r) * 4;
    const l = new THREE.Quaternion(rig.local[o], rig.local[o + 1], rig.local[o + 2], rig.local[o + 3]);
    const rj = rig.joints[r];
    if (rj.parent < 0) {
      g.push(l);
      p.push(new THREE.Vector3(rig.rootPosition[t * 3], rig.rootPosition[t * 3 + 1], rig.rootPosition[t * 3 + 2]));
    } else {
      g.push(g[rj.parent].clone().multiply(l));
      p.push(rj.offset.clone().applyQuaternion(g[rj.parent]).add(p[rj.parent]));
    }
  }
  return p;
}

// ------------------------------------------------------------------------------------------------
// BVH

export interface BvhOptions {
  /** Scale from metres (default 100: centimetres, the usual BVH unit). */
  scale?: number;
  limbLengths?: ArrayLike<number>;
  /** Bone names: the skeleton's (default) or Mixamo's, for retargeting onto a humanoid rig. */
  naming?: RigNaming;
}

/** BVH text for one person of one sample. Channels: root XYZ position + ZXY Euler rotations. */
export function motionToBvh(motion: Motion, sk: Skeleton, person: number, sample = 0, opts: BvhOptions = {}): string {
  const scale = opts.scale ?? 100;
  const rig = buildRig(motion, sk, person, sample, opts.limbLengths, opts.naming);
  const R = rig.joints.length;
  const fmt = (x: number) => (Math.abs(x) < 5e-7 ? '0.000000' : x.toFixed(6));
  const lines: string[] = ['HIERARCHY'];
  const order: number[] = [];
  const write = (r: number, depth: number) => {
    const rj = rig.joints[r];
    const ind = '  '.repeat(depth);
    order.push(r);
    lines.push(`${ind}${rj.parent < 0 ? 'ROOT' : 'JOINT'} ${rj.name}`, `${ind}{`);
    const o = rj.offset;
    lines.push(`${ind}  OFFSET ${fmt(o.x * scale)} ${fmt(o.y * scale)} ${fmt(o.z * scale)}`);
    lines.push(rj.parent < 0
      ? `${ind}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation`
      : `${ind}  CHANNELS 3 Zrotation Xrotation Yrotation`);
    if (rj.children.length === 0) {
      const len = Math.max(0.04, (sk.parents[rj.joint] >= 0 ? rj.offset.length() : 0.1) * 0.5);
      const e = rj.restDir.clone().multiplyScalar(len * scale);
      lines.push(`${ind}  End Site`, `${ind}  {`, `${ind}    OFFSET ${fmt(e.x)} ${fmt(e.y)} ${fmt(e.z)}`, `${ind}  }`);
    }
    for (const c of rj.children) write(c, depth + 1);
    lines.push(`${ind}}`);
  };
  write(0, 0);
  lines.push('MOTION', `Frames: ${rig.frames}`, `Frame Time: ${(1 / rig.fps).toFixed(10)}`);
  const q = new THREE.Quaternion();
  const e = new THREE.Euler();
  const deg = 180 / Math.PI;
  for (let t = 0; t < rig.frames; t++) {
    const vals: string[] = [];
    for (const r of order) {
      if (rig.joints[r].parent < 0) {
        for (let k = 0; k < 3; k++) vals.push(fmt(rig.rootPosition[t * 3 + k] * scale));
      }
      const o = (t * R + r) * 4;
      q.set(rig.local[o], rig.local[o + 1], rig.local[o + 2], rig.local[o + 3]);
      // BVH "Zrotation Xrotation Yrotation" composes R = Rz·Rx·Ry, which is three's Euler order 'ZXY'.
      e.setFromQuaternion(q, 'ZXY');
      vals.push(fmt(e.z * deg), fmt(e.x * deg), fmt(e.y * deg));
    }
    lines.push(vals.join(' '));
  }
  return `${lines.join('\n')}\n`;
}

// ------------------------------------------------------------------------------------------------
// glTF binary

export interface GlbOptions {
  colours?: readonly string[];
  limbLengths?: ArrayLike<number>;
  /** Person indices to include (default all). */
  persons?: number[];
  /**
   * Bone names: the skeleton's (default, every person prefixed P1_, P2_, …) or Mixamo's (person 1
   * unprefixed so a retargeter maps it as is; others P2_, …).
   */
  naming?: RigNaming;
}

/** Scene with one skinned, animated figure per person, plus the animation clip. */
export function buildAnimatedScene(motion: Motion, sk: Skeleton, sample = 0, opts: GlbOptions = {}): { scene: THREE.Scene; clip: THREE.AnimationClip } {
  const colours = opts.colours ?? PERSON_COLOURS;
  const scene = new THREE.Scene();
  scene.name = 'ActFormer';
  const tracks: THREE.KeyframeTrack[] = [];
  const times = Float32Array.from({ length: motion.frames }, (_, t) => t / motion.fps);
  const persons = opts.persons ?? Array.from({ length: motion.persons }, (_, p) => p);
  for (const p of persons) {
    const rig = buildRig(motion, sk, p, sample, opts.limbLengths, opts.naming);
    const prefix = opts.naming === 'mixamo' && p === persons[0] ? '' : `P${p + 1}_`;
    const bones = rig.joints.map((rj) => {
      const bone = new THREE.Bone();
      bone.name = prefix + rj.name;
      bone.position.copy(rj.offset);
      return bone;
    });
    rig.joints.forEach((rj, r) => { if (rj.parent >= 0) bones[rj.parent].add(bones[r]); });
    const R = rig.joints.length;
    // Bind pose = rest pose with the root at its first-frame position.
    bones[0].position.set(rig.rootPosition[0], rig.rootPosition[1], rig.rootPosition[2]);
    const group = new THREE.Group();
    group.name = `Person${p + 1}`;
    group.add(bones[0]);
    group.updateMatrixWorld(true);
    const geo = figureGeometry(rig, bones);
    const mesh = new THREE.SkinnedMesh(geo, new THREE.MeshStandardMaterial({
      color: colours[p % colours.length], roughness: 0.5, metalness: 0.05, name: `${prefix}material`,
    }));
    mesh.name = `${prefix}figure`;
    group.add(mesh);
    mesh.bind(new THREE.Skeleton(bones));
    scene.add(group);
    // Tracks: root translation + every bone's local rotation.
    const rootPos = Float32Array.from(rig.rootPosition);
    tracks.push(new THREE.VectorKeyframeTrack(`${bones[0].name}.position`, Array.from(times), Array.from(rootPos)));
    for (let r = 0; r < R; r++) {
      const vals = new Float32Array(motion.frames * 4);
      for (let t = 0; t < motion.frames; t++) vals.set(rig.local.subarray((t * R + r) * 4, (t * R + r) * 4 + 4), t * 4);
      tracks.push(new THREE.QuaternionKeyframeTrack(`${bones[r].name}.quaternion`, Array.from(times), Array.from(vals)));
    }
  }
  const clip = new THREE.AnimationClip(`motion_seed${motion.seeds[sample]}`, -1, tracks);
  return { scene, clip };
}

/** Skinned geometry (in bind pose): a sphere on each joint, a cylinder along each bone. */
function figureGeometry(rig: Rig, bones: THREE.Bone[]): THREE.BufferGeometry {
  const positions: number[] = [], normals: number[] = [], skinIndex: number[] = [], skinWeight: number[] = [], index: number[] = [];
  const push = (g: THREE.BufferGeometry, m: THREE.Matrix4, bone: number) => {
    g.applyMatrix4(m);
    const base = positions.length / 3;
    const pa = g.getAttribute('position'), na = g.getAttribute('normal');
    for (let i = 0; i < pa.count; i++) {
      positions.push(pa.getX(i), pa.getY(i), pa.getZ(i));
      normals.push(na.getX(i), na.getY(i), na.getZ(i));
      skinIndex.push(bone, 0, 0, 0);
      skinWeight.push(1, 0, 0, 0);
    }
    const ia = g.getIndex()!;
    for (let i = 0; i < ia.count; i++) index.push(base + ia.getX(i));
    g.dispose();
  };
  const world = bones.map((b) => b.getWorldPosition(new THREE.Vector3()));
  const m = new THREE.Matrix4(), q = new THREE.Quaternion(), s = new THREE.Vector3();
  const up = new THREE.Vector3(0, 1, 0);
  rig.joints.forEach((rj, r) => {
    if (rj.helper) return;
    const rad = JOINT_STYLES[jointKind(rj.sourceName)].glbJoint;
    m.compose(world[r], q.identity(), s.set(rad, rad, rad));
    push(new THREE.SphereGeometry(1, 12, 8), m, r);
  });
  rig.joints.forEach((rj, r) => {
    if (rj.parent < 0) return;
    // The bone from the joint this one hangs from to this joint moves with the parent rig joint.
    const from = world[rj.parent], to = world[r];
    const d = new THREE.Vector3().subVectors(to, from);
    const len = d.length();
    if (len < 1e-6) return;
    const rad = JOINT_STYLES[jointKind(rj.sourceName)].glbLimb;
    q.setFromUnitVectors(up, d.normalize());
    m.compose(from, q, s.set(rad, len, rad));
    push(new THREE.CylinderGeometry(1, 1, 1, 10, 1, false).translate(0, 0.5, 0), m, rj.parent);
  });
  const geo = new THREE.BufferGeometry();
  geo.setAttribute('position', new THREE.Float32BufferAttribute(positions, 3));
  geo.setAttribute('normal', new THREE.Float32BufferAttribute(normals, 3));
  geo.setAttribute('skinIndex', new THREE.Uint16BufferAttribute(skinIndex, 4));
  geo.setAttribute('skinWeight', new THREE.Float32BufferAttribute(skinWeight, 4));
  geo.setIndex(index);
  return geo;
}

/** glTF binary (.glb) with one skinned figure per person and the motion as a skeleton animation. */
export async function motionToGlb(motion: Motion, sk: Skeleton, sample = 0, opts: GlbOptions = {}): Promise<ArrayBuffer> {
  const { GLTFExporter } = await import('three/examples/jsm/exporters/GLTFExporter.js');
  const { scene, clip } = buildAnimatedScene(motion, sk, sample, opts);
  const exporter = new GLTFExporter();
  const out = await exporter.parseAsync(scene, { binary: true, animations: [clip], onlyVisible: false });
  scene.traverse((o) => {
    const mesh = o as THREE.Mesh;
    mesh.geometry?.dispose();
    (mesh.material as THREE.Material | undefined)?.dispose?.();
  });
  return out as ArrayBuffer;
}

// ------------------------------------------------------------------------------------------------
// File names and browser download

export function exportBaseName(ctx: ExportContext, motion: Motion, sample = 0): string {
  if (ctx.sequence) {
    const names = ctx.sequence.steps.map((s) => s.class_name ?? `class${s.class_id}`);
    const short = [...names.slice(0, 4), ...(names.length > 4 ? [`and${names.length - 4}more`] : [])].join('-');
    return `${ctx.modelId}_sequence_${short.replace(/[^A-Za-z0-9._-]+/g, '_')}_seed${motion.seeds[0]}`;
  }
  const cls = (ctx.className ?? `class${motion.classId}`).replace(/[^A-Za-z0-9._-]+/g, '_').replace(/^_+|_+$/g, '');
  return `${ctx.modelId}_${cls || `class${motion.classId}`}_seed${motion.seeds[sample]}`;
}

/** Offer bytes/text as a file download (browser only). */
export function downloadBlob(data: BlobPart, fileName: string, type: string): void {
  const url = URL.createObjectURL(new Blob([data], { type }));
  const a = document.createElement('a');
  a.href = url;
  a.download = fileName;
  a.style.display = 'none';
  document.body.appendChild(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10_000);
}
