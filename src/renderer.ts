/**
 * three.js view of generated motion: one solid, lit figure per person (spheres for joints,
 * cylinders for limbs — together they read as capsules), shadows on a ground grid, OrbitControls,
 * a camera that frames every figure. Figures of a batch (variations) stand side by side.
 *
 * All meshes are two InstancedMeshes (joints, limbs) grown only when the figure count grows; the
 * per-frame update writes instance matrices from preallocated scratch objects (no allocation).
 */
import * as THREE from 'three';
import { OrbitControls } from 'three/examples/jsm/controls/OrbitControls.js';
import { jointOffset, jointStyle, PERSON_COLOURS, type Motion, type Skeleton } from './skeleton';

/** Distinct person colours (colour-blind friendly order): blue, orange, green, purple, yellow. */

export interface RendererOptions {
  /** Element receiving seed labels for variations (absolutely positioned children). */
  labelLayer?: HTMLElement;
  colours?: readonly string[];
  /** Draw shadows (default: with 'detailed' quality). */
  shadows?: boolean;
  /** 'detailed' (default): antialiased, shadows, a lit floor. 'fast': for WebGL drawn in
   * software (no GPU), where the detailed floor alone cost ~45 ms a frame: no antialiasing (fixed
   * when the view is created), no shadows, an unlit floor, 3/4 resolution. */
  quality?: DrawQuality;
}

export type DrawQuality = 'detailed' | 'fast';

export class WebGLUnavailableError extends Error {
  constructor(message: string) {
    super(message);
    this.name = 'WebGLUnavailableError';
  }
}

/** Rasterisers that run on the CPU: SwiftShader (Chromium without a usable GPU), Mesa's
 * llvmpipe/softpipe, Windows' Basic Render Driver. */
export function isSoftwareRenderer(name: string): boolean {
  return /swiftshader|llvmpipe|softpipe|software|basic render/i.test(name);
}

/**
 * The WebGL2 renderer's name (unmasked where the browser allows) and whether it draws in
 * software; null when the browser gives no WebGL2 context (three.js needs WebGL2).
 */
export function probeWebGL(): { name: string; software: boolean } | null {
  try {
    const gl = document.createElement('canvas').getContext('webgl2');
    if (!gl) return null;
    const info = gl.getExtension('WEBGL_debug_renderer_info');
    const name = String(gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER) ?? '');
    gl.getExtension('WEBGL_lose_context')?.loseContext();   // browsers cap live contexts
    return { name, software: isSoftwareRenderer(name) };
  } catch {
    return null;
  }
}

interface Layout {
  /** Per sample: x/z shift so each sample's mean root sits in its slot. */
  shift: Float32Array; // [B, 3]
  spacing: number;
  /** Unit x/z direction of the row of samples (the screen's right axis of the framed view). */
  axis: [number, number];
}

const UP = new THREE.Vector3(0, 1, 0);

/** Camera presets of the view. */
export type ViewPreset = 'three-quarter' | 'front' | 'side' | 'top' | 'orbit';
export const VIEW_PRESETS: readonly ViewPreset[] = ['three-quarter', 'front', 'side', 'top', 'orbit'];

export class MotionRenderer {
  readonly renderer: THREE.WebGLRenderer;
  readonly scene = new THREE.Scene();
  readonly camera: THREE.PerspectiveCamera;
  readonly controls: OrbitControls;
  private sun: THREE.DirectionalLight;
  private floor: THREE.Mesh;
  private floorMaterials: Record<DrawQuality, THREE.Material>;
  quality: DrawQuality;
  private joints: THREE.InstancedMesh;
  private limbs: THREE.InstancedMesh;
  private capacityFigures = 0;
  private motion: Motion | null = null;
  private skeleton: Skeleton | null = null;
  private layout: Layout = { shift: new Float32Array(3), spacing: 2, axis: [1, 0] };
  private jointRadius = new Float32Array(0);
  private limbRadius = new Float32Array(0);
  /** Interpolated positions of the current frame [B, P, J, 3], render space. */
  private pose = new Float32Array(0);
  private colours: THREE.Color[];
  private labels: HTMLElement[] = [];
  private labelLayer?: HTMLElement;
  private labelTexts: string[] = [];
  private highlighted = -1;
  private framePosition = 0;
  private resizeObserver?: ResizeObserver;
  private needsLabelUpdate = true;
  private needsDraw = true;
  private boundsCenter = new THREE.Vector3();
  /** How frameCamera() looks at the figures. */
  private preset: ViewPreset = 'three-quarter';
  /** Follow: the camera moves with the figures' centre (long sequences walk out of a fixed view). */
  private follow = true;
  private followCentre = new THREE.Vector3();
  /** The largest one-frame extent around the figures' centre, over the whole motion. */
  private localBox = new THREE.Box3();
  private boundsRadius = 1;
  private box = new THREE.Box3(new THREE.Vector3(-1, 0, -1), new THREE.Vector3(1, 1.8, 1));
  // scratch (no per-frame allocation)
  private m4 = new THREE.Matrix4();
  private v0 = new THREE.Vector3();
  private v1 = new THREE.Vector3();
  private dir = new THREE.Vector3();
  private q = new THREE.Quaternion();
  private s = new THREE.Vector3();
  private tmpColour = new THREE.Color();

  constructor(readonly canvas: HTMLCanvasElement, opts: RendererOptions = {}) {
    let renderer: THREE.WebGLRenderer;
    try {
      renderer = new THREE.WebGLRenderer({ canvas, antialias: (opts.quality ?? 'detailed') === 'detailed', powerPreference: 'high-performance' });
    } catch (e) {
      throw new WebGLUnavailableError(`WebGL2 is not available in this browser (${e instanceof Error ? e.message : e}).`);
    }
    this.renderer = renderer;
    renderer.outputColorSpace = THREE.SRGBColorSpace;
    renderer.toneMapping = THREE.ACESFilmicToneMapping;
    renderer.toneMappingExposure = 1.05;
    renderer.shadowMap.type = THREE.PCFShadowMap;
    this.colours = (opts.colours ?? PERSON_COLOURS).map((c) => new THREE.Color(c));
    this.labelLayer = opts.labelLayer;

    const bg = new THREE.Color('#1b2130');
    this.scene.background = bg;
    this.scene.fog = new THREE.Fog(bg, 12, 36);

    this.camera = new THREE.PerspectiveCamera(40, 1, 0.05, 200);
    this.camera.position.set(2.5, 1.8, 4.5);
    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.enableDamping = true;
    this.controls.dampingFactor = 0.12;
    this.controls.maxPolarAngle = Math.PI * 0.495;
    this.controls.minDistance = 0.5;
    this.controls.maxDistance = 40;
    this.controls.target.set(0, 0.9, 0);
    this.controls.addEventListener('change', () => { this.needsLabelUpdate = true; });

    // Lights: sky/ground fill + a warm key light casting shadows + a cool rim light.
    this.scene.add(new THREE.HemisphereLight('#dfe9ff', '#3a3228', 1.1));
    const sun = new THREE.DirectionalLight('#fff3e0', 2.6);
    sun.position.set(3, 6, 4);
    sun.castShadow = true;
    sun.shadow.mapSize.set(2048, 2048);
    sun.shadow.bias = -0.0004;
    sun.shadow.normalBias = 0.02;
    this.sun = sun;
    this.scene.add(sun, sun.target);
    const rim = new THREE.DirectionalLight('#9ec5ff', 0.8);
    rim.position.set(-4, 3, -5);
    this.scene.add(rim);

    // Ground: a matte floor receiving shadows with a grid (withGrid); the fast floor has the same
    // grid, unlit: on a software GL the lit, shadowed floor was most of each frame.
    this.floorMaterials = {
      detailed: withGrid(new THREE.MeshStandardMaterial({ color: '#141925', roughness: 0.92, metalness: 0 })),
      fast: withGrid(new THREE.MeshBasicMaterial({ color: '#1a2030' })),
    };
    this.floor = new THREE.Mesh(new THREE.CircleGeometry(1, 96).rotateX(-Math.PI / 2), this.floorMaterials.detailed);
    this.floor.receiveShadow = true;
    this.floor.name = 'floor';
    this.scene.add(this.floor);
    this.setGround(new THREE.Vector3(), 8);

    const jointGeo = new THREE.SphereGeometry(1, 20, 14);
    const limbGeo = new THREE.CylinderGeometry(1, 1, 1, 16, 1, false).translate(0, 0.5, 0);
    const mat = new THREE.MeshStandardMaterial({ color: '#ffffff', roughness: 0.45, metalness: 0.05 });
    this.joints = new THREE.InstancedMesh(jointGeo, mat, 1);
    this.limbs = new THREE.InstancedMesh(limbGeo, mat, 1);
    for (const m of [this.joints, this.limbs]) {
      m.castShadow = true;
      m.receiveShadow = true;
      m.count = 0;
      m.frustumCulled = false;
      m.instanceMatrix.setUsage(THREE.DynamicDrawUsage);
      m.setColorAt(0, new THREE.Color(1, 1, 1)); // instance colours from the start: one shader variant
      this.scene.add(m);
    }

    if (typeof ResizeObserver !== 'undefined') {
      this.resizeObserver = new ResizeObserver(() => this.resize());
      this.resizeObserver.observe(canvas.parentElement ?? canvas);
    }
    this.quality = opts.quality ?? 'detailed';
    this.setQuality(this.quality, opts.shadows);
  }

  /** Switch between detailed and fast drawing (antialiasing stays as the view was created). */
  setQuality(quality: DrawQuality, shadows = quality === 'detailed'): void {
    this.quality = quality;
    this.renderer.shadowMap.enabled = shadows;
    this.floor.material = this.floorMaterials[quality];
    this.floor.receiveShadow = shadows;
    for (const m of [this.joints, this.limbs]) (m.material as THREE.Material).needsUpdate = true;
    this.resize();
  }

  /** Number of figures (samples × persons) shown. */
  get figureCount(): number {
    return this.motion ? this.motion.batch * this.motion.persons : 0;
  }

  /**
   * Show a new motion. `labels` (one per sample) are drawn above each sample when given.
   * The camera reframes when `frame` is true (e.g. a new model or a new number of samples).
   */
  setMotion(motion: Motion, skeleton: Skeleton, opts: { labels?: string[]; frame?: boolean } = {}): void {
    const figures = motion.batch * motion.persons;
    const J = motion.numJoints;
    const layoutChanged = !this.motion || this.motion.batch !== motion.batch || this.motion.persons !== motion.persons || this.skeleton !== skeleton;
    this.motion = motion;
    this.skeleton = skeleton;
    this.ensureCapacity(figures, J, skeleton.edges.length);
    this.computeRadii(skeleton);
    this.layout = this.computeLayout(motion);
    this.pose = this.pose.length === figures * J * 3 ? this.pose : new Float32Array(figures * J * 3);
    this.joints.count = figures * J;
    this.limbs.count = figures * skeleton.edges.length;
    this.applyColours();
    this.setLabels(opts.labels ?? []);
    this.computeBounds();
    this.setFrame(this.framePosition);
    if (opts.frame || layoutChanged) this.frameCamera();
  }

  /** Highlight one sample of a batch (others are drawn paler); -1 for none. */
  setHighlight(sample: number): void {
    this.highlighted = sample;
    this.applyColours();
    this.labels.forEach((l, i) => { l.classList.toggle('active', i === sample); });
  }

  /** Pose all figures at a fractional frame (linear interpolation between neighbouring frames). */
  setFrame(position: number): void {
    this.framePosition = position;
    if (this.labels.length) this.needsLabelUpdate = true;
    const m = this.motion;
    const sk = this.skeleton;
    if (!m || !sk) return;
    const T = m.frames;
    const J = m.numJoints;
    let f0 = Math.floor(position);
    let w = position - f0;
    if (f0 >= T - 1) { f0 = T - 1; w = 0; }
    if (f0 < 0) { f0 = 0; w = 0; }
    const f1 = Math.min(T - 1, f0 + 1);
    const pose = this.pose;
    const src = m.joints;
    const shift = this.layout.shift;
    for (let b = 0; b < m.batch; b++) {
      const sx = shift[b * 3], sz = shift[b * 3 + 2];
      for (let p = 0; p < m.persons; p++) {
        const o0 = jointOffset(m, b, p, f0, 0);
        const o1 = jointOffset(m, b, p, f1, 0);
        const dst = (b * m.persons + p) * J * 3;
        for (let k = 0; k < J * 3; k += 3) {
          pose[dst + k] = src[o0 + k] + (src[o1 + k] - src[o0 + k]) * w + sx;
          pose[dst + k + 1] = src[o0 + k + 1] + (src[o1 + k + 1] - src[o0 + k + 1]) * w;
          pose[dst + k + 2] = src[o0 + k + 2] + (src[o1 + k + 2] - src[o0 + k + 2]) * w + sz;
        }
      }
    }
    const figures = m.batch * m.persons;
    const edges = sk.edges;
    const q = this.q;
    for (let fig = 0; fig < figures; fig++) {
      const base = fig * J * 3;
      for (let j = 0; j < J; j++) {
        const r = this.jointRadius[j];
        this.v0.set(pose[base + j * 3], pose[base + j * 3 + 1], pose[base + j * 3 + 2]);
        this.s.set(r, r, r);
        q.identity();
        this.m4.compose(this.v0, q, this.s);
        this.joints.setMatrixAt(fig * J + j, this.m4);
      }
      for (let e = 0; e < edges.length; e++) {
        const [a, c] = edges[e];
        this.v0.set(pose[base + a * 3], pose[base + a * 3 + 1], pose[base + a * 3 + 2]);
        this.v1.set(pose[base + c * 3], pose[base + c * 3 + 1], pose[base + c * 3 + 2]);
        this.dir.subVectors(this.v1, this.v0);
        const len = this.dir.length();
        if (len > 1e-6) q.setFromUnitVectors(UP, this.dir.multiplyScalar(1 / len));
        else q.identity();
        const r = this.limbRadius[c];
        this.s.set(r, len, r);
        this.m4.compose(this.v0, q, this.s);
        this.limbs.setMatrixAt(fig * edges.length + e, this.m4);
      }
    }
    this.joints.instanceMatrix.needsUpdate = true;
    this.limbs.instanceMatrix.needsUpdate = true;
  }

  /**
   * Look from a preset direction (relative to where the figures face): three-quarter (the
   * default), front, side, top, or orbit (three-quarter, slowly turning); reframes at once.
   */
  setView(preset: ViewPreset): void {
    this.preset = preset;
    this.controls.autoRotate = preset === 'orbit';
    this.controls.autoRotateSpeed = 1.5;
    this.frameCamera();
  }

  get view(): ViewPreset { return this.preset; }

  /** Keep the figures' centre in view as they travel (orbiting and zooming still work). */
  setFollow(on: boolean): void {
    this.follow = on;
    this.frameCamera();
  }

  get following(): boolean { return this.follow; }

  /** How far the figures' centre travels over the motion (m, horizontal extent of the path). */
  get travel(): number {
    const whole = this.box.getSize(this.v0), one = this.localBox.getSize(this.v1);
    return Math.max(whole.x - one.x, whole.z - one.z, 0);
  }

  /** The figures' centre (mean root, horizontal; height of the bounds' centre) at the shown pose. */
  private poseCentre(out: THREE.Vector3): THREE.Vector3 {
    const m = this.motion!;
    const J = m.numJoints, figures = m.batch * m.persons;
    let x = 0, z = 0;
    for (let f = 0; f < figures; f++) { x += this.pose[f * J * 3]; z += this.pose[f * J * 3 + 2]; }
    return out.set(x / figures, this.boundsCenter.y, z / figures);
  }

  /** Point the camera so every figure, over every frame, is in view (front three-quarter view). */
  frameCamera(): void {
    const m = this.motion;
    if (!m) return;
    // following: frame one frame's extent around the current centre, not the whole path
    const box = this.follow
      ? this.localBox.clone().translate(this.poseCentre(this.followCentre).clone().setY(0))
      : this.box;
    const center = box.getCenter(new THREE.Vector3());
    const forward = this.facing(m);
    // Three-quarter view for one sample (28° off the facing direction), nearly frontal for a row
    // of variations; look slightly down. Presets turn from the facing direction.
    const p = this.preset;
    const turn = p === 'front' ? 0 : p === 'side' ? Math.PI / 2 : m.batch > 1 ? 0.12 : 0.49;
    forward.applyAxisAngle(UP, turn);
    const elev = p === 'top' ? 1.45 : p === 'front' || p === 'side' ? 0.08 : m.batch > 1 ? 0.2 : 0.26;
    const back = new THREE.Vector3(forward.x * Math.cos(elev), Math.sin(elev), forward.z * Math.cos(elev)).normalize();
    const right = new THREE.Vector3().crossVectors(UP, back).normalize();
    const camUp = new THREE.Vector3().crossVectors(back, right);
    const tanV = Math.tan(THREE.MathUtils.degToRad(this.camera.fov) / 2);
    const tanH = tanV * Math.max(0.3, this.camera.aspect);
    // Smallest distance at which all 8 corners of the motion's bounds fit the view, plus margin.
    let dist = 1.2;
    const c = new THREE.Vector3();
    for (let i = 0; i < 8; i++) {
      c.set(i & 1 ? box.max.x : box.min.x, i & 2 ? box.max.y : box.min.y, i & 4 ? box.max.z : box.min.z).sub(center);
      const x = Math.abs(c.dot(right)), y = Math.abs(c.dot(camUp)), z = c.dot(back);
      dist = Math.max(dist, z + (x * 1.12) / tanH, z + (y * 1.12) / tanV);
    }
    this.controls.target.copy(center);
    this.camera.position.copy(center).addScaledVector(back, dist);
    this.setGround(center, dist);
    this.camera.near = Math.max(0.02, dist / 100);
    this.camera.far = dist * 20 + 50;
    this.camera.updateProjectionMatrix();
    this.controls.update();
    // Shadow camera covers the figures.
    const radius = box.getSize(c).length() / 2;
    const sh = this.sun.shadow.camera;
    const ext = radius * 1.3 + 0.5;
    sh.left = -ext; sh.right = ext; sh.top = ext; sh.bottom = -ext;
    sh.near = 0.1; sh.far = 40;
    sh.updateProjectionMatrix();
    this.sun.target.position.copy(center).setY(0);
    this.sun.position.set(center.x + 3, 8, center.z + 5);
    this.needsLabelUpdate = true;
  }

  /** Centre the floor under the figures and size it (and the fog) to the view. */
  private setGround(center: THREE.Vector3, dist: number): void {
    this.floor.position.set(center.x, 0, center.z);
    this.floor.scale.setScalar(Math.max(15, dist * 5));
    const fog = this.scene.fog as THREE.Fog;
    fog.near = dist * 1.6;
    fog.far = dist * 4.5;
  }

  /** Compile every shader program off the main thread where the browser can
   * (KHR_parallel_shader_compile): the first frame then does not block for it. */
  async prepare(): Promise<void> {
    await this.renderer.compileAsync(this.scene, this.camera);
  }

  /** Render one frame (call from the animation loop). */
  render(): void {
    if (this.follow && this.motion) {
      // move camera and target by the centre's travel since the last frame
      const c = this.poseCentre(this.v1);
      this.dir.subVectors(c, this.followCentre).setY(0);
      if (this.dir.lengthSq() > 0) {
        this.camera.position.add(this.dir);
        this.controls.target.add(this.dir);
        this.setGround(this.floor.position.clone().add(this.dir), this.camera.position.distanceTo(this.controls.target));
        this.sun.target.position.add(this.dir);
        this.sun.position.add(this.dir);
        this.followCentre.copy(c);
        this.needsLabelUpdate = true;
      }
    }
    this.controls.update();
    this.draw();
  }

  /** Render only when the view changed (camera moved or damping, resize, first frame): while
   * the page waits for its first motion, drawing an unchanged empty scene 60 times a second
   * takes CPU from the WASM compile and the model download (with a software GL, most of it). */
  renderIfChanged(): void {
    if (this.controls.update() || this.needsDraw) this.draw();
  }

  private draw(): void {
    this.needsDraw = false;
    this.renderer.render(this.scene, this.camera);
    if (this.needsLabelUpdate) this.updateLabels();
  }

  resize(): void {
    const el = this.canvas.parentElement ?? this.canvas;
    const w = Math.max(1, el.clientWidth);
    const h = Math.max(1, el.clientHeight);
    const pixelRatio = Math.min(globalThis.devicePixelRatio || 1, 2) * (this.quality === 'fast' ? 0.75 : 1);
    if (this.renderer.getPixelRatio() !== pixelRatio) this.renderer.setPixelRatio(pixelRatio);
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.needsLabelUpdate = true;
    this.needsDraw = true;
  }

  dispose(): void {
    this.resizeObserver?.disconnect();
    this.controls.dispose();
    this.joints.geometry.dispose();
    this.limbs.geometry.dispose();
    (this.joints.material as THREE.Material).dispose();
    for (const m of Object.values(this.floorMaterials)) m.dispose();
    this.floor.geometry.dispose();
    for (const l of this.labels) l.remove();
    this.renderer.dispose();
  }

  // ---------------------------------------------------------------------------------------------

  private ensureCapacity(figures: number, J: number, E: number): void {
    if (figures <= this.capacityFigures && this.joints.instanceMatrix.count >= figures * J && this.limbs.instanceMatrix.count >= figures * E) return;
    const cap = Math.max(figures, this.capacityFigures * 2, 2);
    for (const which of ['joints', 'limbs'] as const) {
      const old = this[which];
      const n = cap * (which === 'joints' ? J : E);
      const mesh = new THREE.InstancedMesh(old.geometry, old.material, n);
      mesh.castShadow = true;
      mesh.receiveShadow = true;
      mesh.frustumCulled = false;
      mesh.instanceMatrix.setUsage(THREE.DynamicDrawUsage);
      mesh.setColorAt(0, new THREE.Color(1, 1, 1));
      this.scene.remove(old);
      old.dispose();
      this.scene.add(mesh);
      this[which] = mesh;
    }
    this.capacityFigures = cap;
  }

  private computeRadii(sk: Skeleton): void {
    const J = sk.names.length;
    if (this.jointRadius.length !== J) {
      this.jointRadius = new Float32Array(J);
      this.limbRadius = new Float32Array(J);
    }
    for (let j = 0; j < J; j++) {
      const style = jointStyle(sk, j);
      this.jointRadius[j] = style.viewJoint;
      this.limbRadius[j] = style.viewLimb;
    }
  }

  private computeLayout(m: Motion): Layout {
    const shift = new Float32Array(m.batch * 3);
    // Variations stand in a row along the screen's right axis of the view frameCamera() picks,
    // so that seed s, s+1, … read left to right whichever way the figures face.
    const back = this.facing(m).applyAxisAngle(UP, m.batch > 1 ? 0.12 : 0.49);
    const right = new THREE.Vector3(back.z, 0, -back.x).normalize();
    let width = 0.8;
    const centres: [number, number][] = [];
    for (let b = 0; b < m.batch; b++) {
      let sx = 0, sz = 0, n = 0, lo = Infinity, hi = -Infinity;
      for (let p = 0; p < m.persons; p++) {
        for (let t = 0; t < m.frames; t++) {
          const o = jointOffset(m, b, p, t, 0);
          sx += m.joints[o]; sz += m.joints[o + 2]; n++;
          for (let j = 0; j < m.numJoints; j++) {
            const along = m.joints[o + j * 3] * right.x + m.joints[o + j * 3 + 2] * right.z;
            if (along < lo) lo = along;
            if (along > hi) hi = along;
          }
        }
      }
      centres.push([sx / n, sz / n]);
      width = Math.max(width, hi - lo);
    }
    const spacing = width + 0.6;
    for (let b = 0; b < m.batch; b++) {
      const offset = (b - (m.batch - 1) / 2) * spacing;
      shift[b * 3] = offset * right.x - centres[b][0];
      shift[b * 3 + 2] = offset * right.z - centres[b][1];
    }
    return { shift, spacing, axis: [right.x, right.z] };
  }

  private computeBounds(): void {
    const m = this.motion!;
    const box = new THREE.Box3();
    const shift = this.layout.shift;
    for (let b = 0; b < m.batch; b++) {
      for (let p = 0; p < m.persons; p++) {
        for (let t = 0; t < m.frames; t++) {
          for (let j = 0; j < m.numJoints; j++) {
            const o = jointOffset(m, b, p, t, j);
            this.v0.set(m.joints[o] + shift[b * 3], m.joints[o + 1], m.joints[o + 2] + shift[b * 3 + 2]);
            box.expandByPoint(this.v0);
          }
        }
      }
    }
    box.min.y = Math.min(box.min.y, 0);
    this.box.copy(box);
    // every frame's joints about that frame's centre (mean root), for the follow view
    const local = new THREE.Box3();
    const figures = m.batch * m.persons;
    for (let t = 0; t < m.frames; t++) {
      let cx = 0, cz = 0;
      for (let b = 0; b < m.batch; b++) {
        for (let p = 0; p < m.persons; p++) {
          const o = jointOffset(m, b, p, t, 0);
          cx += m.joints[o] + shift[b * 3]; cz += m.joints[o + 2] + shift[b * 3 + 2];
        }
      }
      cx /= figures; cz /= figures;
      for (let b = 0; b < m.batch; b++) {
        for (let p = 0; p < m.persons; p++) {
          for (let j = 0; j < m.numJoints; j++) {
            const o = jointOffset(m, b, p, t, j);
            this.v0.set(m.joints[o] + shift[b * 3] - cx, m.joints[o + 1], m.joints[o + 2] + shift[b * 3 + 2] - cz);
            local.expandByPoint(this.v0);
          }
        }
      }
    }
    local.min.y = Math.min(local.min.y, 0);
    this.localBox.copy(local);
    box.getCenter(this.boundsCenter);
    this.boundsRadius = box.getSize(this.v1).length() / 2;
  }

  /** Mean facing direction (horizontal) of everyone in sample 0, from hips and shoulders. */
  private facing(m: Motion): THREE.Vector3 {
    const names = this.skeleton!.names.map((n) => n.toLowerCase());
    const idx = (n: string) => names.indexOf(n);
    const pairs = [[idx('hipleft'), idx('hipright')], [idx('shoulderleft'), idx('shoulderright')]].filter(([a, b]) => a >= 0 && b >= 0);
    const f = new THREE.Vector3();
    const left = new THREE.Vector3();
    for (let p = 0; p < m.persons; p++) {
      for (let t = 0; t < m.frames; t += 5) {
        left.set(0, 0, 0);
        for (const [a, b] of pairs) {
          const oa = jointOffset(m, 0, p, t, a), ob = jointOffset(m, 0, p, t, b);
          left.x += m.joints[oa] - m.joints[ob];
          left.z += m.joints[oa + 2] - m.joints[ob + 2];
        }
        // forward = left × up
        f.x += -left.z; f.z += left.x;
      }
    }
    f.y = 0;
    if (f.length() < 1e-3 * m.frames || m.persons > 1) {
      // People facing each other cancel out: look across the line joining them instead.
      if (m.persons > 1) {
        const a = jointOffset(m, 0, 0, 0, 0), b = jointOffset(m, 0, m.persons - 1, 0, 0);
        const dx = m.joints[b] - m.joints[a], dz = m.joints[b + 2] - m.joints[a + 2];
        if (Math.hypot(dx, dz) > 0.2) {
          const perp = new THREE.Vector3(-dz, 0, dx).normalize();
          if (f.length() > 1e-6 && perp.dot(f) < 0) perp.negate();
          else if (f.length() <= 1e-6 && perp.z < 0) perp.negate();
          return perp;
        }
      }
      if (f.length() < 1e-6) return new THREE.Vector3(0, 0, 1);
    }
    return f.normalize();
  }

  private applyColours(): void {
    const m = this.motion, sk = this.skeleton;
    if (!m || !sk) return;
    const J = m.numJoints, E = sk.edges.length;
    const c = this.tmpColour;
    for (let b = 0; b < m.batch; b++) {
      const dim = this.highlighted >= 0 && m.batch > 1 && b !== this.highlighted;
      for (let p = 0; p < m.persons; p++) {
        const fig = b * m.persons + p;
        const base = this.colours[p % this.colours.length];
        const tone = (side: string, jointish: boolean) => {
          c.copy(base);
          // Left side lighter, right side darker: the figure's handedness reads at a glance.
          if (side === 'left') c.offsetHSL(0, 0, 0.1);
          else if (side === 'right') c.offsetHSL(0, -0.05, -0.1);
          if (jointish) c.offsetHSL(0, -0.05, 0.06);
          if (dim) c.lerp(this.tmpGrey, 0.55);
          return c;
        };
        for (let j = 0; j < J; j++) this.joints.setColorAt(fig * J + j, tone(sk.side[j], true));
        for (let e = 0; e < E; e++) this.limbs.setColorAt(fig * E + e, tone(sk.side[sk.edges[e][1]], false));
      }
    }
    if (this.joints.instanceColor) this.joints.instanceColor.needsUpdate = true;
    if (this.limbs.instanceColor) this.limbs.instanceColor.needsUpdate = true;
  }
  private tmpGrey = new THREE.Color('#8a93a6');

  private setLabels(texts: string[]): void {
    if (!this.labelLayer) return;
    const same = texts.length === this.labelTexts.length && texts.every((t, i) => t === this.labelTexts[i]);
    if (!same) {
      for (const l of this.labels) l.remove();
      this.labels = texts.map((t, i) => {
        const el = document.createElement('div');
        el.className = 'figure-label';
        el.textContent = t;
        el.dataset.sample = String(i);
        el.classList.toggle('active', i === this.highlighted);
        this.labelLayer!.appendChild(el);
        return el;
      });
      this.labelTexts = texts;
    }
    this.needsLabelUpdate = true;
  }

  private updateLabels(): void {
    this.needsLabelUpdate = false;
    const m = this.motion;
    if (!m || !this.labels.length) return;
    const w = this.canvas.clientWidth, h = this.canvas.clientHeight;
    const top = this.boundsCenter.y + this.boundsRadius * 0.5;
    const J = m.numJoints;
    this.labels.forEach((el, b) => {
      // above where sample b is now (its persons' mean root as drawn)
      let x = 0, z = 0;
      for (let p = 0; p < m.persons; p++) { const o = (b * m.persons + p) * J * 3; x += this.pose[o]; z += this.pose[o + 2]; }
      this.v0.set(x / m.persons, Math.max(top, 2.0), z / m.persons).project(this.camera);
      const visible = this.v0.z < 1;
      el.style.display = visible ? '' : 'none';
      el.style.transform = `translate(-50%, -100%) translate(${((this.v0.x + 1) / 2) * w}px, ${((1 - this.v0.y) / 2) * h}px)`;
    });
  }
}

/** A 1 m grid and a 0.25 m sub-grid drawn in the floor's shader (anti-aliased, lit and shadowed
 * with the floor where its material is; no line primitives to clip). */
function withGrid<M extends THREE.Material>(mat: M): M {
  mat.onBeforeCompile = (shader) => {
    shader.vertexShader = shader.vertexShader
      .replace('#include <common>', '#include <common>\nvarying vec2 vGridPos;')
      .replace('#include <worldpos_vertex>', '#include <worldpos_vertex>\nvGridPos = (modelMatrix * vec4(transformed, 1.0)).xz;');
    shader.fragmentShader = shader.fragmentShader
      .replace('#include <common>', `#include <common>
varying vec2 vGridPos;
float gridLine(vec2 p, float spacing, float width) {
  vec2 c = p / spacing;
  vec2 w = fwidth(c);
  vec2 g = abs(fract(c - 0.5) - 0.5) / max(w, vec2(1e-4));
  float fade = 1.0 - smoothstep(0.15, 0.6, max(w.x, w.y));
  return (1.0 - min(min(g.x, g.y) / width, 1.0)) * fade;
}`)
      .replace('#include <color_fragment>', `#include <color_fragment>
float gMinor = gridLine(vGridPos, 0.25, 0.75);
float gMajor = gridLine(vGridPos, 1.0, 1.0);
diffuseColor.rgb = mix(diffuseColor.rgb, vec3(0.075, 0.09, 0.13), gMinor * 0.7);
diffuseColor.rgb = mix(diffuseColor.rgb, vec3(0.17, 0.2, 0.29), gMajor * 0.85);`);
  };
  return mat;
}
