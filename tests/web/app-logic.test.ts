/** Framework-free app logic: URL state, playback clock, skeleton from metadata, SHA-256 fallback. */
import { createHash } from 'node:crypto';
import { describe, expect, it } from 'vitest';
import { Player } from '../../src/player';
import { isSoftwareRenderer } from '../../src/renderer';
import { sha256js } from '../../src/sha256';
import {
  JOINT_STYLES, jointKind, NTU_PARENTS, NTU_SKELETON, PERSON_COLOURS, restDirection, skeletonFromMeta,
} from '../../src/skeleton';
import {
  readParams, resolveAction, resolveBackend, resolveModel, resolveSeed, resolveSequence, resolveVariations, writeParams, type AppState,
} from '../../src/state';

const classes = [
  { index: 0, name: 'handshake', label: 'Handshake' },
  { index: 1, name: 'hug', label: 'Hug' },
  { index: 2, name: 'punch', label: 'Punch / slap' },
];

describe('URL state', () => {
  it('round-trips model, action (by name), seed, variations and backend', () => {
    const s: AppState = {
      model: 'cmu-2p', action: 2, seed: 4294967295, variations: 4, backend: 'wasm', fp16: false,
      sequence: '', seqLoop: false, seqInPlace: false, seqFeet: false,
    };
    const q = writeParams(s, classes);
    expect(q).toBe('?model=cmu-2p&action=punch&seed=4294967295&n=4&backend=wasm&fp16=0');
    const p = readParams(q);
    expect(resolveModel(p.model, ['x', 'cmu-2p'], 'x')).toEqual({ value: 'cmu-2p' });
    expect(resolveAction(p.action, classes)).toEqual({ value: 2 });
    expect(resolveSeed(p.seed, () => 0)).toEqual({ value: 4294967295, notice: undefined });
    expect(resolveVariations(p.n)).toEqual({ value: 4 });
    expect(resolveBackend(p.backend)).toEqual({ value: 'wasm' });
    expect(writeParams({ ...s, variations: 1, backend: 'auto', fp16: true }, classes)).toBe('?model=cmu-2p&action=punch&seed=4294967295');
  });
  it('round-trips a sequence and its options, readable in the address bar', () => {
    const s: AppState = {
      model: 'cmu-2p', action: 0, seed: 12, variations: 1, backend: 'auto', fp16: true,
      sequence: 'punch:7,hug,handshake:*:40', seqLoop: true, seqInPlace: false, seqFeet: true,
    };
    const q = writeParams(s, classes);
    expect(q).toBe('?model=cmu-2p&action=handshake&seed=12&seq=punch:7,hug,handshake:*:40&sloop=1&feet=1');
    const p = readParams(q);
    expect(resolveSequence(p.seq, classes, 60)).toEqual({ value: 'punch:7,hug,handshake:*:40' });
    expect([p.sloop, p.inplace, p.feet]).toEqual(['1', undefined, '1']);
    // labels and indices are written back as names
    expect(resolveSequence('Punch / slap:7,1', classes, 60)).toEqual({ value: 'punch:7,hug' });
  });
  it('a sequence in the link that cannot be read falls back to a single clip, saying why', () => {
    const r = resolveSequence('punch,jump', classes, 60);
    expect(r.value).toBe('');
    expect(r.notice).toMatch(/Step 2 \(“jump”\): unknown action “jump”.*Showing a single clip instead/);
    expect(resolveSequence('', classes, 60)).toEqual({ value: '' });
  });
  it('accepts an action index or label too', () => {
    expect(resolveAction('1', classes).value).toBe(1);
    expect(resolveAction('punch / slap', classes).value).toBe(2);
    expect(resolveAction('HUG', classes).value).toBe(1);
  });
  it('falls back with a notice for unknown values', () => {
    expect(resolveModel('nope', ['a', 'b'], 'a')).toMatchObject({ value: 'a', notice: expect.stringMatching(/nope.*a/) });
    expect(resolveAction('moonwalk', classes)).toMatchObject({ value: 0, notice: expect.stringMatching(/moonwalk.*Handshake/) });
    expect(resolveAction('7', classes)).toMatchObject({ value: 0, notice: expect.any(String) });
    expect(resolveSeed('x1', () => 5)).toMatchObject({ value: 5, notice: expect.stringMatching(/whole number.*5/) });
    expect(resolveSeed('4294967296', () => 5)).toMatchObject({ value: 0, notice: expect.stringMatching(/reduced/) });
    expect(resolveVariations('12')).toMatchObject({ value: 8, notice: expect.any(String) });
    expect(resolveVariations('abc')).toMatchObject({ value: 1, notice: expect.any(String) });
    expect(resolveBackend('cuda')).toMatchObject({ value: 'auto', notice: expect.any(String) });
  });
  it('missing parameters take defaults without notices', () => {
    const p = readParams('');
    expect(resolveModel(p.model, ['a'], 'a')).toEqual({ value: 'a' });
    expect(resolveAction(p.action, classes)).toEqual({ value: 0 });
    expect(resolveSeed(p.seed, () => 9)).toEqual({ value: 9 });
  });
});

describe('drawing quality: software WebGL is recognised by its renderer name', () => {
  it('names of CPU rasterisers are software, GPU names are not', () => {
    for (const name of [
      'ANGLE (Google, Vulkan 1.3.0 (SwiftShader Device (Subzero) (0x0000C0DE)), SwiftShader driver)',
      'Google SwiftShader', 'llvmpipe (LLVM 15.0.6, 256 bits)', 'Mesa softpipe',
      'ANGLE (Microsoft, Microsoft Basic Render Driver Direct3D11 vs_5_0 ps_5_0, D3D11)',
    ]) expect(isSoftwareRenderer(name), name).toBe(true);
    for (const name of [
      'ANGLE (NVIDIA, NVIDIA GeForce RTX 3060 Direct3D11 vs_5_0 ps_5_0, D3D11)', 'Apple M1', 'ANGLE (Intel, Mesa Intel(R) UHD Graphics 620 (KBL GT2), OpenGL 4.6)',
      'Mali-G78', 'Adreno (TM) 650', 'WebKit WebGL', '',
    ]) expect(isSoftwareRenderer(name), name).toBe(false);
  });
});

describe('Player', () => {
  it('advances at fps × speed and loops', () => {
    const p = new Player();
    p.setClip(60, 30);
    p.tick(0.25); p.tick(0.25);
    expect(p.frame).toBe(15);
    p.tick(5); // a long stall (background tab) advances at most 0.25 s
    expect(p.frame).toBe(22);
    p.seek(15);
    p.speed = 2;
    p.tick(0.25);
    expect(p.frame).toBe(30);
    p.tick(0.25); p.tick(0.25);
    expect(p.frame).toBe(0); // 60 frames → wrapped
  });
  it('stops at the last frame without loop; toggling restarts', () => {
    const p = new Player();
    p.setClip(10, 30);
    p.loop = false;
    p.tick(0.25); p.tick(0.25);
    expect(p.frame).toBe(9);
    expect(p.playing).toBe(false);
    p.toggle();
    expect(p.frame).toBe(0);
    expect(p.playing).toBe(true);
  });
  it('steps and seeks within range, pausing', () => {
    const p = new Player();
    p.setClip(10, 30);
    p.step(-1);
    expect(p.frame).toBe(9);
    expect(p.playing).toBe(false);
    p.loop = false;
    p.step(5);
    expect(p.frame).toBe(9);
    p.seek(-3);
    expect(p.frame).toBe(0);
  });
});

describe('skeleton', () => {
  it('NTU-25 parents match export/actformer/skeleton.py', () => {
    expect(NTU_PARENTS).toEqual(NTU_SKELETON.parents);
    expect(NTU_SKELETON.parents).toEqual([-1, 0, 20, 2, 20, 4, 5, 6, 20, 8, 9, 10, 0, 12, 13, 14, 0, 16, 17, 18, 1, 7, 7, 11, 11]);
    expect(NTU_SKELETON.edges).toHaveLength(24);
    expect(NTU_SKELETON.fkOrder[0]).toBe(0);
    const pos = new Map(NTU_SKELETON.fkOrder.map((j, i) => [j, i]));
    for (const [p, c] of NTU_SKELETON.edges) expect(pos.get(p)!).toBeLessThan(pos.get(c)!);
    expect(NTU_SKELETON.side[4]).toBe('left');
    expect(NTU_SKELETON.side[8]).toBe('right');
  });
  it('rejects malformed joint lists', () => {
    expect(() => skeletonFromMeta([{ index: 0, name: 'a', parent: -1 }, { index: 1, name: 'b', parent: -1 }])).toThrow(/one root/);
    expect(() => skeletonFromMeta([{ index: 0, name: 'a', parent: 1 }, { index: 1, name: 'b', parent: 0 }])).toThrow();
  });
});

describe('sha256 (pure-JS fallback for non-secure contexts)', () => {
  it.each([0, 1, 55, 56, 63, 64, 65, 1000, 100_003])('matches node:crypto for %i bytes', (n) => {
    const data = new Uint8Array(n).map((_, i) => (i * 31 + 7) & 255);
    const hex = Buffer.from(sha256js(data)).toString('hex');
    expect(hex).toBe(createHash('sha256').update(data).digest('hex'));
  });
});

describe('one skeleton table', () => {
  // The values as the renderer and the exporters computed them from joint names before the
  // table existed: the table must reproduce them for every NTU joint and rig helper.
  const before = (name: string) => {
    const n = name.toLowerCase();
    let jr = 0.042, lr = 0.032;
    if (n === 'head') { jr = 0.105; lr = 0.045; } else if (/neck/.test(n)) { jr = 0.045; lr = 0.045; }
    else if (/spine/.test(n)) { jr = 0.06; lr = 0.058; } else if (/hip/.test(n)) { jr = 0.055; lr = 0.05; }
    else if (/tip|thumb/.test(n)) { jr = 0.014; lr = 0.012; } else if (/hand/.test(n)) { jr = 0.03; lr = 0.022; }
    else if (/wrist/.test(n)) { jr = 0.03; lr = 0.026; } else if (/foot/.test(n)) { jr = 0.035; lr = 0.03; }
    else if (/ankle/.test(n)) { jr = 0.038; lr = 0.033; } else if (/knee/.test(n)) { jr = 0.048; lr = 0.045; }
    else if (/shoulder/.test(n)) { jr = 0.05; lr = 0.04; } else if (/elbow/.test(n)) { jr = 0.04; lr = 0.035; }
    const glbJoint = n === 'head' ? 0.1 : /tip|thumb/.test(n) ? 0.012 : /hand|wrist/.test(n) ? 0.028 : /spine|hip/.test(n) ? 0.05 : 0.04;
    const glbLimb = /tip|thumb/.test(n) ? 0.01 : /spine|neck|head/.test(n) ? 0.045 : 0.028;
    return { viewJoint: jr, viewLimb: lr, glbJoint, glbLimb };
  };
  const restBefore = (j: number): number[] => {
    const sk = NTU_SKELETON, n = sk.names[j].toLowerCase();
    const sx = sk.side[j] === 'left' ? 1 : sk.side[j] === 'right' ? -1 : 0;
    let d: number[];
    if (sk.parents[j] < 0) d = [0, 1, 0];
    else if (/hip/.test(n)) d = [sx, -0.35, 0];
    else if (/knee|ankle/.test(n)) d = [0, -1, 0];
    else if (/foot/.test(n)) d = [0, -0.2, 1];
    else if (/thumb/.test(n)) d = [sx * 0.6, 0, 0.8];
    else if (/shoulder|elbow|wrist|hand/.test(n) && sx !== 0) d = [sx, 0, 0];
    else if (sx !== 0) d = [sx, 0, 0];
    else d = [0, 1, 0];
    const len = Math.hypot(...d);
    return d.map((v) => v / len);
  };
  const helpers = ['SpineBase_to_HipLeft', 'SpineShoulder_to_ShoulderRight', 'HandLeft_to_ThumbLeft'];

  it('gives every NTU joint and rig helper the radii and rest direction it had', () => {
    for (const name of [...NTU_SKELETON.names, ...helpers]) {
      const s = JOINT_STYLES[jointKind(name)];
      expect({ viewJoint: s.viewJoint, viewLimb: s.viewLimb, glbJoint: s.glbJoint, glbLimb: s.glbLimb }, name).toEqual(before(name));
    }
    NTU_SKELETON.names.forEach((name, j) => {
      const got = restDirection(NTU_SKELETON, j);
      restBefore(j).forEach((v, k) => { expect(got[k], `${name}[${k}]`).toBeCloseTo(v, 12); });
    });
  });

  it('mirrors left and right rest directions, and knows five person colours', () => {
    const left = NTU_SKELETON.names.indexOf('ThumbLeft'), right = NTU_SKELETON.names.indexOf('ThumbRight');
    const [lx, ly, lz] = restDirection(NTU_SKELETON, left), [rx, ry, rz] = restDirection(NTU_SKELETON, right);
    expect([lx, ly, lz]).toEqual([-rx, ry, rz]);
    expect(lx).toBeGreaterThan(0);
    expect(new Set(PERSON_COLOURS).size).toBe(5);
  });
});
