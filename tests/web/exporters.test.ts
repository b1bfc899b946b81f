/**
 * Writers produce files that parse back: JSON, NPY, BVH (through three's BVHLoader, ≤ 1 cm),
 * glTF binary (structure + animation). Uses a real model's output when one is available, and a
 * synthetic motion otherwise.
 */
import * as THREE from 'three';
import { BVHLoader } from 'three/examples/jsm/loaders/BVHLoader.js';
import { beforeAll, describe, expect, it } from 'vitest';
import {
  buildRig, MIXAMO_NAMES, motionToBvh, motionToGlb, motionToJson, motionToNpy, npyBytes, parseNpy, rigPositions,
  exportBaseName, type MotionJson,
} from '../../src/exporters';
import { ActFormerModel } from '../../src/model';
import { jointOffset, NTU_SKELETON, skeletonFromMeta, type Motion, type Skeleton } from '../../src/skeleton';
import { availableModelIds, diskFetch, loadOrtWeb, readMeta } from './helpers';

/** A wobbly synthetic 2-person motion with NTU-like proportions (fallback when no model). */
function syntheticMotion(batch = 2, persons = 2, frames = 20): Motion {
  const sk = NTU_SKELETON;
  const J = 25;
  const joints = new Float32Array(batch * persons * frames * J * 3);
  const m: Motion = { joints, batch, persons, frames, numJoints: J, fps: 30, classId: 3, seeds: [10, 11].slice(0, batch) };
  const dirs: Record<number, [number, number, number]> = {};
  for (let b = 0; b < batch; b++) for (let p = 0; p < persons; p++) for (let t = 0; t < frames; t++) {
    const ph = t * 0.3 + p + b;
    for (const j of sk.fkOrder) {
      const o = jointOffset(m, b, p, t, j);
      if (sk.parents[j] < 0) { joints.set([p * 1.2 + 0.1 * Math.sin(ph), 0.95, 0.05 * t], o); continue; }
      const k = Math.sin(ph + j);
      dirs[j] = [Math.sin(j * 1.7) + 0.4 * k, Math.cos(j * 0.9) * 0.8 + (j < 4 || j === 20 ? 1.5 : -0.5), 0.5 * Math.cos(ph * 0.7 + j)];
      const d = dirs[j];
      const n = Math.hypot(...d);
      const L = 0.05 + (j % 5) * 0.06;
      const po = jointOffset(m, b, p, t, sk.parents[j]);
      joints.set([joints[po] + (L * d[0]) / n, joints[po + 1] + (L * d[1]) / n, joints[po + 2] + (L * d[2]) / n], o);
    }
  }
  return m;
}

let motion: Motion;
let skeleton: Skeleton = NTU_SKELETON;
let limbLengths: number[] | undefined;
let source = 'synthetic motion';

beforeAll(async () => {
  const id = availableModelIds()[0];
  if (!id) { motion = syntheticMotion(); return; }
  const meta = readMeta(id);
  const { base, fetch } = diskFetch();
  const model = await ActFormerModel.load({ baseUrl: base, id, fetch, backend: 'wasm', getOrt: loadOrtWeb });
  motion = (await model.generate(Math.min(1, meta.classes.length - 1), 99, 2)).motion;
  skeleton = skeletonFromMeta(meta.joints);
  limbLengths = meta.limb_lengths;
  source = `model ${id}`;
  await model.dispose();
});

function worstJointError(a: (p: number, t: number, j: number) => THREE.Vector3, m: Motion, sample: number, persons: number[]): number {
  let worst = 0;
  for (const p of persons) for (let t = 0; t < m.frames; t++) for (let j = 0; j < m.numJoints; j++) {
    const o = jointOffset(m, sample, p, t, j);
    worst = Math.max(worst, a(p, t, j).distanceTo(new THREE.Vector3(m.joints[o], m.joints[o + 1], m.joints[o + 2])));
  }
  return worst;
}

describe('JSON', () => {
  it('round-trips joints (≤ 1e-6 m), skeleton and provenance', () => {
    const ctx = { modelId: 'm', className: 'wave', classLabel: 'Wave', skeleton, limbLengths };
    const doc = JSON.parse(motionToJson(motion, ctx, 1)) as MotionJson;
    expect(doc.format).toBe('actformer-motion');
    expect(doc.seed).toBe(motion.seeds[1]);
    expect(doc.joint_names).toEqual(skeleton.names);
    expect(doc.joints.length).toBe(motion.persons);
    expect(doc.joints[0].length).toBe(motion.frames);
    const err = worstJointError((p, t, j) => new THREE.Vector3(...doc.joints[p][t][j] as [number, number, number]), motion, 1, [...Array(motion.persons).keys()]);
    expect(err).toBeLessThanOrEqual(1e-6 * Math.sqrt(3));
  });
  it('makes safe file names', () => {
    expect(exportBaseName({ modelId: 'cmu-2p', className: 'punch / slap', skeleton }, motion, 0)).toBe(`cmu-2p_punch_slap_seed${motion.seeds[0]}`);
  });
});

describe('NPY', () => {
  it('round-trips a sample [P, T, J, 3] and a batch [B, P, T, J, 3] exactly', () => {
    const one = parseNpy(motionToNpy(motion, 1));
    expect(one.shape).toEqual([motion.persons, motion.frames, motion.numJoints, 3]);
    const n = one.data.length;
    expect(Array.from(one.data)).toEqual(Array.from(motion.joints.subarray(n, 2 * n)));
    const all = parseNpy(motionToNpy(motion));
    expect(all.shape).toEqual([motion.batch, motion.persons, motion.frames, motion.numJoints, 3]);
    expect(Array.from(all.data)).toEqual(Array.from(motion.joints));
  });
  it('writes a 64-byte aligned v1.0 header numpy accepts', () => {
    const b = npyBytes(new Float32Array([1, 2, 3]), [3]);
    const hlen = b[8] | (b[9] << 8);
    expect((10 + hlen) % 64).toBe(0);
    const header = new TextDecoder().decode(b.subarray(10, 10 + hlen));
    expect(header).toMatch(/^\{'descr': '<f4', 'fortran_order': False, 'shape': \(3,\), \} *\n$/);
  });
});

describe('rig (rotations derived from positions)', () => {
  // Bones are rigid in a rig; the model's are equal to limb_lengths only within 1e-3 m (contract),
  // so that is the bound here (a synthetic motion with rigid bones is reproduced to float precision).
  it('forward kinematics of the rig reproduces every joint (≤ 1e-3 m)', () => {
    for (let p = 0; p < motion.persons; p++) {
      const rig = buildRig(motion, skeleton, p, 0);
      const rigIndex = skeleton.names.map((n) => rig.joints.findIndex((r) => !r.helper && r.name === n));
      const cache = new Map<number, THREE.Vector3[]>();
      const err = worstJointError((_pp, t, j) => {
        if (!cache.has(t)) cache.set(t, rigPositions(rig, t));
        return cache.get(t)![rigIndex[j]];
      }, motion, 0, [p]);
      expect(err, source).toBeLessThanOrEqual(source === 'synthetic motion' ? 1e-5 : 1e-3);
    }
  });
});

describe('BVH', () => {
  it('re-read through three.js BVHLoader reproduces the joints (≤ 1 cm), for every person', () => {
    for (let p = 0; p < motion.persons; p++) {
      const text = motionToBvh(motion, skeleton, p, 0);
      const { skeleton: bvhSkel, clip } = new BVHLoader().parse(text);
      expect(clip.duration).toBeCloseTo((motion.frames - 1) / motion.fps, 5);
      const root = bvhSkel.bones[0];
      const byName = new Map(bvhSkel.bones.map((b) => [b.name, b]));
      // Pose frame t straight from the clip's keyframes (one key per BVH frame).
      const pose = (t: number) => {
        for (const track of clip.tracks) {
          const [name, prop] = track.name.split('.');
          const bone = byName.get(name)!;
          if (prop === 'position') bone.position.fromArray(track.values, t * 3);
          else bone.quaternion.fromArray(track.values, t * 4);
        }
        root.updateMatrixWorld(true);
      };
      expect(clip.tracks[0].times.length).toBe(motion.frames);
      let posed = -1;
      const err = worstJointError((_pp, t, j) => {
        if (posed !== t) { pose(t); posed = t; }
        const bone = byName.get(skeleton.names[j]);
        if (!bone) throw new Error(`BVH lacks joint ${skeleton.names[j]}`);
        return bone.getWorldPosition(new THREE.Vector3()).multiplyScalar(1 / 100); // cm → m
      }, motion, 0, [p]);
      if (process.env.SHOW_ERR) console.log(`BVH max joint error ${source} person ${p}: ${(err * 1000).toFixed(3)} mm`);
      expect(err, `${source}, person ${p}`).toBeLessThanOrEqual(0.01);
    }
  });
  it('declares one frame per model frame at the model fps', () => {
    const text = motionToBvh(motion, skeleton, 0);
    expect(text).toMatch(new RegExp(`Frames: ${motion.frames}\\n`));
    expect(text).toMatch(/Frame Time: 0\.0333333/);
    expect(text.startsWith('HIERARCHY\nROOT SpineBase')).toBe(true);
  });
});

describe('retarget-friendly BVH and GLB (Mixamo bone names, T-pose rest)', () => {
  /** BVH hierarchy: each joint's parent name and rest offset (cm), read from the text itself. */
  function hierarchy(text: string) {
    const joints = new Map<string, { parent: string | null; offset: number[] }>();
    const stack: string[] = [];
    let pending: string | null = null;
    for (const line of text.slice(0, text.indexOf('MOTION')).split('\n').map((l) => l.trim())) {
      const m = /^(ROOT|JOINT) (\S+)$/.exec(line);
      if (m) { pending = m[2]; joints.set(pending, { parent: stack.at(-1) ?? null, offset: [] }); continue; }
      if (line === 'End Site') { pending = '#end'; continue; }
      if (line === '{') { stack.push(pending ?? '#end'); pending = null; continue; }
      if (line === '}') { stack.pop(); continue; }
      const o = /^OFFSET (\S+) (\S+) (\S+)$/.exec(line);
      if (o && stack.at(-1) !== '#end') joints.get(stack.at(-1)!)!.offset = o.slice(1).map(Number);
    }
    return joints;
  }

  it('names every bone as Mixamo does, in a humanoid hierarchy, and replays the joints (≤ 1 cm)', () => {
    const text = motionToBvh(motion, skeleton, 0, 0, { naming: 'mixamo' });
    const h = hierarchy(text);
    const chain = (name: string) => {
      const out = [name];
      for (let p = h.get(name)?.parent; p; p = h.get(p)?.parent ?? null) out.push(p);
      return out.reverse().join(' > ');
    };
    expect(text.startsWith('HIERARCHY\nROOT Hips\n')).toBe(true);
    expect(chain('Head')).toBe('Hips > Spine > Spine1 > Neck > Head');
    expect(chain('LeftHand')).toBe('Hips > Spine > Spine1 > LeftShoulder > LeftArm > LeftForeArm > LeftHand');
    expect(chain('RightHandThumb4')).toBe('Hips > Spine > Spine1 > RightShoulder > RightArm > RightForeArm > RightHand > RightHandMiddle1 > RightHandThumb1 > RightHandThumb4');
    expect(chain('LeftToeBase')).toBe('Hips > LHipJoint > LeftUpLeg > LeftLeg > LeftFoot > LeftToeBase');
    expect(chain('RightToeBase')).toBe('Hips > RHipJoint > RightUpLeg > RightLeg > RightFoot > RightToeBase');
    expect(new Set(h.keys())).toEqual(new Set(Object.values(MIXAMO_NAMES)));
    // T-pose rest, facing +Z: arms straight out along ±X, legs straight down, feet forward, spine up
    const off = (n: string) => h.get(n)!.offset;
    const along = (n: string, axis: number, sign: number) => {
      const o = off(n), len = Math.hypot(...o);
      expect(sign * o[axis] / len, `${n} ${o}`).toBeGreaterThan(0.95);
    };
    for (const n of ['LeftForeArm', 'LeftHand', 'LeftArm']) along(n, 0, 1);
    for (const n of ['RightForeArm', 'RightHand', 'RightArm']) along(n, 0, -1);
    for (const n of ['LeftLeg', 'LeftFoot', 'RightLeg', 'RightFoot']) along(n, 1, -1);
    for (const n of ['Spine', 'Spine1', 'Neck', 'Head']) along(n, 1, 1);
    expect(off('LeftToeBase')[2]).toBeGreaterThan(0);
    // the motion replays: joint positions from the BVH equal the model's
    const { skeleton: bvhSkel, clip } = new BVHLoader().parse(text);
    const byName = new Map(bvhSkel.bones.map((b) => [b.name, b]));
    let posed = -1;
    const err = worstJointError((_p, t, j) => {
      if (posed !== t) {
        for (const track of clip.tracks) {
          const [name, prop] = track.name.split('.');
          const bone = byName.get(name)!;
          if (prop === 'position') bone.position.fromArray(track.values, t * 3);
          else bone.quaternion.fromArray(track.values, t * 4);
        }
        bvhSkel.bones[0].updateMatrixWorld(true);
        posed = t;
      }
      return byName.get(MIXAMO_NAMES[skeleton.names[j]])!.getWorldPosition(new THREE.Vector3()).multiplyScalar(1 / 100);
    }, motion, 0, [0]);
    expect(err).toBeLessThanOrEqual(0.01);
  });

  it('GLB: person 1 carries the plain Mixamo names, further persons a P2_ prefix', async () => {
    if (typeof (globalThis as { FileReader?: unknown }).FileReader === 'undefined') installFileReader();
    const glb = new Uint8Array(await motionToGlb(motion, skeleton, 0, { naming: 'mixamo' }));
    const dv = new DataView(glb.buffer, glb.byteOffset, glb.byteLength);
    const gltf = JSON.parse(new TextDecoder().decode(glb.subarray(20, 20 + dv.getUint32(12, true))).trim());
    const names = new Set(gltf.nodes.map((n: { name?: string }) => n.name));
    for (const n of ['Hips', 'Spine1', 'LeftArm', 'LeftUpLeg', 'RightToeBase']) expect(names.has(n)).toBe(true);
    if (motion.persons > 1) expect(names.has('P2_Hips')).toBe(true);
    expect(gltf.animations[0].channels.length).toBeGreaterThan(0);
  });
});

describe('glTF binary', () => {
  it('writes a GLB with a skin per person and a skeleton animation', async () => {
    if (typeof (globalThis as { FileReader?: unknown }).FileReader === 'undefined') installFileReader();
    const glb = new Uint8Array(await motionToGlb(motion, skeleton, 0));
    const dv = new DataView(glb.buffer, glb.byteOffset, glb.byteLength);
    expect(dv.getUint32(0, true)).toBe(0x46546c67); // 'glTF'
    expect(dv.getUint32(4, true)).toBe(2);
    expect(dv.getUint32(8, true)).toBe(glb.byteLength);
    const jsonLen = dv.getUint32(12, true);
    const gltf = JSON.parse(new TextDecoder().decode(glb.subarray(20, 20 + jsonLen)).trim());
    expect(gltf.skins).toHaveLength(motion.persons);
    expect(gltf.animations).toHaveLength(1);
    const paths = new Set(gltf.animations[0].channels.map((c: { target: { path: string } }) => c.target.path));
    expect(paths).toEqual(new Set(['translation', 'rotation']));
    const names = new Set(gltf.nodes.map((n: { name?: string }) => n.name));
    for (let p = 1; p <= motion.persons; p++) expect(names.has(`P${p}_SpineBase`)).toBe(true);
  });
});

/** Minimal FileReader for GLTFExporter in Node (readAsArrayBuffer / readAsDataURL). */
function installFileReader() {
  class FR {
    result: ArrayBuffer | string | null = null;
    onloadend: (() => void) | null = null;
    onload: (() => void) | null = null;
    readAsArrayBuffer(blob: Blob) { void blob.arrayBuffer().then((b) => { this.result = b; this.onload?.(); this.onloadend?.(); }); }
    readAsDataURL(blob: Blob) {
      void blob.arrayBuffer().then((b) => {
        this.result = `data:${blob.type || 'application/octet-stream'};base64,${Buffer.from(b).toString('base64')}`;
        this.onload?.(); this.onloadend?.();
      });
    }
  }
  (globalThis as { FileReader?: unknown }).FileReader = FR;
}

describe('ZIP (every variation in one download)', () => {
  it('stores files that read back byte for byte, CRCs checked; unzip(1) agrees', async () => {
    const { zipStore, unzipStore, crc32 } = await import('../../src/zip');
    expect(crc32(new TextEncoder().encode('123456789'))).toBe(0xcbf43926);  // the CRC-32 check value
    const files = [
      { name: 'a_seed1.json', data: new TextEncoder().encode(motionToJson(motion, { modelId: 'm', skeleton }, 0)) },
      { name: 'a_seed1.npy', data: motionToNpy(motion, 0) },
      { name: 'ünïcode.bvh', data: new TextEncoder().encode(motionToBvh(motion, skeleton, 0, 0)) },
    ];
    const zip = zipStore(files);
    const back = unzipStore(zip);
    expect(back.map((f) => f.name)).toEqual(files.map((f) => f.name));
    back.forEach((f, i) => { expect(Buffer.from(f.data).equals(Buffer.from(files[i].data))).toBe(true); });
    expect(() => zipStore([files[0], files[0]])).toThrow(/duplicate/);
    // an independent reader: Info-ZIP's unzip, where installed
    const { execFileSync } = await import('node:child_process');
    const { mkdtempSync, writeFileSync, rmSync } = await import('node:fs');
    const { join } = await import('node:path');
    const { tmpdir } = await import('node:os');
    let listing = '';
    const dir = mkdtempSync(join(tmpdir(), 'zip-'));
    try {
      writeFileSync(join(dir, 'x.zip'), zip);
      listing = execFileSync('unzip', ['-t', join(dir, 'x.zip')], { encoding: 'utf8' });
    } catch (e) {
      if ((e as NodeJS.ErrnoException).code !== 'ENOENT') throw e;
    } finally {
      rmSync(dir, { recursive: true, force: true });
    }
    if (listing) expect(listing).toMatch(/No errors detected/);
  });
});
