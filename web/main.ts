/**
 * The app: model/action/seed controls, generation, playback, variations, downloads, URL state,
 * error handling. The library lives in src/; this file only wires it to the page.
 */
import {
  exportBaseName, downloadBlob, motionToBvh, motionToGlb, motionToJson, motionToNpy, type ExportContext,
} from '../src/exporters';
import {
  ActFormerModel, errorText, formatBytes, loadManifest, loadMeta, ModelLoadError,
  type Backend, type BackendChoice, type BackendEvent, type GenerateResult, type ModelMeta, type Progress,
} from '../src/model';
import { parseSeed, randomSeed, UINT32_MAX } from '../src/noise';
import { Player } from '../src/player';
import { MotionRenderer, PERSON_COLOURS, webglAvailable, WebGLUnavailableError } from '../src/renderer';
import {
  readParams, resolveAction, resolveBackend, resolveModel, resolveSeed, resolveVariations, writeParams,
  type AppState,
} from '../src/state';
import { getOrt, numThreads, probeWebGPU, warmUp } from './ort';

const MODELS_URL = new URL('./models/', document.baseURI).href;
const t0 = performance.now();

// ---- DOM -----------------------------------------------------------------------------------
const $ = <T extends HTMLElement>(id: string) => {
  const el = document.getElementById(id);
  if (!el) throw new Error(`#${id} missing`);
  return el as T;
};
const ui = {
  model: $<HTMLSelectElement>('model'),
  modelInfo: $('model-info'),
  action: $<HTMLSelectElement>('action'),
  actionPrev: $<HTMLButtonElement>('action-prev'),
  actionNext: $<HTMLButtonElement>('action-next'),
  seed: $<HTMLInputElement>('seed'),
  seedMsg: $('seed-msg'),
  random: $<HTMLButtonElement>('random'),
  variations: $<HTMLSelectElement>('variations'),
  generate: $<HTMLButtonElement>('generate'),
  auto: $<HTMLInputElement>('auto'),
  downloads: $('downloads'),
  downloadsBvh: $('downloads-bvh'),
  downloadSample: $('download-sample'),
  backend: $<HTMLSelectElement>('backend'),
  fp16Row: $('fp16-row'),
  fp16: $<HTMLInputElement>('fp16'),
  canvas: $<HTMLCanvasElement>('view'),
  viewport: $('viewport'),
  labels: $('labels'),
  notices: $('notices'),
  loading: $('loading'),
  loadingText: $('loading-text'),
  progress: $('progress'),
  progressBar: $('progress-bar'),
  error: $('error'),
  errorText: $('error-text'),
  retry: $<HTMLButtonElement>('retry'),
  noWebgl: $('nowebgl'),
  play: $<HTMLButtonElement>('play'),
  stepBack: $<HTMLButtonElement>('step-back'),
  stepFwd: $<HTMLButtonElement>('step-fwd'),
  scrub: $<HTMLInputElement>('scrub'),
  frameLabel: $('frame-label'),
  loop: $<HTMLInputElement>('loop'),
  speed: $<HTMLSelectElement>('speed'),
  statusBackend: $('status-backend'),
  statusTime: $('status-time'),
  statusSize: $('status-size'),
  credit: $('credit'),
};

// ---- State ---------------------------------------------------------------------------------
interface ModelEntry { id: string; meta?: ModelMeta; error?: string }

const models = new Map<string, ModelEntry>();
let manifestIds: string[] = [];
const state: AppState = { model: '', action: 0, seed: 0, variations: 1, backend: 'auto', fp16: true };
let model: ActFormerModel | null = null;
let loadingId: string | null = null;
/** The fp16 preference the current model was loaded with (it may have fallen back to fp32). */
let loadedWithFp16 = true;
let loadAbort: AbortController | null = null;
let last: GenerateResult | null = null;
let selectedSample = 0;
let renderer: MotionRenderer | null = null;
const player = new Player();
let generation = 0;
let pending = false;
let running: Promise<void> | null = null;
let firstMotionAt: number | null = null;
const events: { t: number; kind: string; text: string }[] = [];

function log(kind: string, text: string) {
  events.push({ t: Math.round(performance.now() - t0), kind, text });
  if (events.length > 200) events.shift();
}

// ---- Notices, loading, errors ---------------------------------------------------------------
function notify(text: string, level: 'warn' | 'info' | 'error' = 'warn', timeoutMs = level === 'info' ? 6000 : 0) {
  log(`notice:${level}`, text);
  const el = document.createElement('div');
  el.className = `notice ${level}`;
  el.setAttribute('role', level === 'error' ? 'alert' : 'status');
  const span = document.createElement('span');
  span.textContent = text;
  const close = document.createElement('button');
  close.type = 'button';
  close.textContent = '×';
  close.title = 'Dismiss';
  close.setAttribute('aria-label', 'Dismiss');
  close.onclick = () => el.remove();
  el.append(span, close);
  ui.notices.append(el);
  while (ui.notices.children.length > 4) ui.notices.firstElementChild?.remove();
  if (timeoutMs) setTimeout(() => el.remove(), timeoutMs);
}

function showProgress(p: Progress | null, label?: string) {
  if (!p) { ui.loading.hidden = true; return; }
  ui.loading.hidden = false;
  const pct = Math.round(p.fraction * 100);
  ui.progressBar.style.width = `${pct}%`;
  ui.progress.setAttribute('aria-valuenow', String(pct));
  const name = label ?? '';
  ui.loadingText.textContent =
    p.phase === 'metadata' ? `Loading ${name}…`
      : p.phase === 'download' ? `Downloading ${name} — ${formatBytes(p.loaded)}${p.total ? ` of ${formatBytes(p.total)}` : ''}`
        : p.phase === 'verify' ? `Verifying ${name} (sha256)…`
          : `Starting the runtime for ${name}…`;
}

function showError(message: string | null) {
  ui.error.hidden = !message;
  if (message) ui.errorText.textContent = message;
}

// ---- Status line --------------------------------------------------------------------------
function updateStatus() {
  const b = model?.backend;
  ui.statusBackend.textContent = b ? (b === 'webgpu' ? 'WebGPU' : 'WASM') : '—';
  ui.statusBackend.className = `chip ${b ?? ''}`;
  ui.statusBackend.title = model ? `Inference backend: ${model.backendReason}` : 'Inference backend';
  if (last) {
    const n = last.motion.batch;
    ui.statusTime.textContent = `${last.runMs.toFixed(1)} ms${n > 1 ? ` for ${n} (${(last.runMs / n).toFixed(1)} ms each)` : ''}`;
    ui.statusTime.title = `Inference time of the last run (noise + run: ${last.ms.toFixed(1)} ms)`;
  } else ui.statusTime.textContent = '—';
  ui.statusSize.textContent = model ? `${formatBytes(model.sizeBytes)}${model.fp16 ? ' fp16' : ''}` : '—';
}

// ---- Renderer ------------------------------------------------------------------------------
function initRenderer() {
  if (!webglAvailable()) {
    showNoWebgl('This page draws the figures with WebGL2, which this browser or device does not provide (it may be disabled, or the GPU is blocklisted). You can still generate motion and download it.');
    return;
  }
  try {
    renderer = new MotionRenderer(ui.canvas, { labelLayer: ui.labels });
  } catch (e) {
    showNoWebgl(e instanceof WebGLUnavailableError ? e.message : `The 3D view could not start: ${errorText(e)}`);
    return;
  }
  ui.canvas.addEventListener('webglcontextlost', (e) => {
    e.preventDefault();
    notify('The WebGL context was lost; the view resumes when the browser restores it.', 'warn');
  });
}

/**
 * Start drawing. Called once the model download is under way: compiling the shaders is the
 * first frame's big cost, and it then overlaps with the network and the WASM compile.
 */
function startRenderLoop() {
  const r = renderer;
  if (!r || loopStarted) return;
  loopStarted = true;
  let prev = performance.now();
  r.renderer.setAnimationLoop((now: number) => {
    const dt = (now - prev) / 1000;
    prev = now;
    if (last) {
      const before = player.frame;
      r.setFrame(player.tick(dt));
      if (player.frame !== before || !player.playing) syncPlaybar();
    }
    if (last) r.render();
    else r.renderIfChanged();
    if (last && firstMotionAt === null) {
      firstMotionAt = performance.now();
      performance.mark('actformer:first-motion');
      log('first-motion', `${Math.round(firstMotionAt - t0)} ms after script start, ${Math.round(firstMotionAt)} ms after navigation`);
    }
  });
}
let loopStarted = false;

function showNoWebgl(text: string) {
  ui.noWebgl.hidden = false;
  ui.noWebgl.textContent = text;
  ui.canvas.hidden = true;
  log('nowebgl', text);
}

// ---- Models ---------------------------------------------------------------------------------
async function loadCatalogue(): Promise<void> {
  try {
    manifestIds = (await loadManifest(MODELS_URL)).models;
  } catch (e) {
    showError(`The model list could not be loaded: ${errorText(e)}`);
    ui.retry.onclick = () => location.reload();
    throw e;
  }
  await Promise.all(manifestIds.map(async (id) => {
    const entry: ModelEntry = { id };
    models.set(id, entry);
    try {
      entry.meta = await loadMeta(MODELS_URL, id);
    } catch (e) {
      entry.error = errorText(e);
    }
  }));
  ui.model.replaceChildren(...manifestIds.map((id) => {
    const m = models.get(id)!;
    const o = new Option(m.meta ? `${m.meta.title}` : `${id} (unavailable)`, id);
    if (m.meta) o.title = `${m.meta.persons} person${m.meta.persons > 1 ? 's' : ''}, ${m.meta.classes.length} actions`;
    return o;
  }));
  ui.model.disabled = manifestIds.length === 0;
}

function fillActions(meta: ModelMeta) {
  ui.action.replaceChildren(...meta.classes.map((c) => new Option(c.label || c.name, String(c.index))));
  ui.action.disabled = false;
  ui.action.value = String(state.action);
}

function describeModel(meta: ModelMeta) {
  const persons = `${meta.persons} person${meta.persons > 1 ? 's' : ''}`;
  const secs = (meta.frames / meta.fps).toFixed(1);
  const steps = meta.training?.steps;
  const train = steps ? ` · trained ${steps.toLocaleString()} steps` : steps === 0 ? ' · untrained' : '';
  // the headline number, always beside the reference it must be read against: real held-out
  // takes scored against disjoint real takes (protocol v2), never a set compared with itself
  const ev = meta.evaluation as { generated?: Record<string, { mean?: number } | null>; real?: Record<string, { mean?: number } | null>; protocol?: { version?: number; class_names?: string[] } } | undefined;
  const fid = ev?.generated?.fid_heldout?.mean, floor = ev?.real?.fid_heldout?.mean;
  let score = '';
  if (typeof fid === 'number' && typeof floor === 'number') {
    const n = ev?.protocol?.class_names?.length;
    score = ` · FID ${fid.toFixed(1)} vs held-out takes (real takes score ${floor.toFixed(1)} against each other: ${(fid / floor).toFixed(1)}× that floor${n ? `, ${n} classes` : ''})`;
  }
  const sigma = meta.postprocess?.smooth_root_sigma_frames;
  const filter = sigma ? ` · root low-pass σ ${sigma} frames` : '';
  ui.modelInfo.textContent = `${persons} · ${meta.frames} frames (${secs} s at ${meta.fps} fps) · ${meta.classes.length} actions${train}${score}${filter}`;
  ui.modelInfo.title = score
    ? 'FID: distance between the motion features of generated and real clips, lower is better. Its yardstick is the held-out floor: real takes the model never saw, scored against other unseen real takes.'
    : '';
  const d = meta.dataset ?? {};
  const licence = d.licence ?? d.license;
  ui.credit.textContent = `Motion data: ${d.name ?? 'unknown dataset'}${d.attribution ? ` — ${d.attribution}` : ''}${licence ? ` (licence: ${licence})` : ''}.`;
  ui.fp16Row.hidden = !meta.onnx_fp16;
  if (meta.onnx_fp16) {
    const diff = meta.onnx_fp16.max_abs_diff_m;
    ui.fp16Row.title = `${formatBytes(meta.onnx_fp16.bytes)} instead of ${formatBytes(meta.onnx.bytes)}${diff !== undefined ? `; differs by at most ${(diff * 1000).toFixed(2)} mm` : ''}`;
  }
}

async function selectModel(id: string): Promise<boolean> {
  const entry = models.get(id);
  state.model = id;
  ui.model.value = id;
  if (!entry?.meta) {
    showError(`Model “${id}” cannot be used: ${entry?.error ?? 'its metadata is missing'}.`);
    ui.retry.onclick = () => void retryCatalogueEntry(id);
    return false;
  }
  const meta = entry.meta;
  if (state.action >= meta.classes.length) state.action = 0;
  fillActions(meta);
  describeModel(meta);
  if (model?.id === id && loadedWithFp16 === state.fp16) return true;
  loadAbort?.abort();
  const abort = new AbortController();
  loadAbort = abort;
  loadingId = id;
  showError(null);
  setBusy(true);
  const old = model;
  model = null;
  updateStatus();
  let lastPhase = '';
  let fileLabel = useFp16(meta) ? meta.onnx_fp16!.file : meta.onnx.file;
  try {
    const loaded = await ActFormerModel.load({
      baseUrl: MODELS_URL, id, meta, backend: state.backend, allowFp16: state.fp16, signal: abort.signal,
      getOrt, numThreads: numThreads(),
      onProgress: (p) => {
        if (loadAbort !== abort) return;
        if (p.phase !== lastPhase) log('load-phase', `${id}: ${p.phase}`); // a timeline in hook.events
        lastPhase = p.phase;
        showProgress(p, fileLabel);
      },
      onBackendChange: (e) => onBackendChange(e),
      onNotice: (text) => { notify(text, 'warn'); fileLabel = meta.onnx.file; },
    });
    if (loadAbort !== abort) { void loaded.dispose(); return false; }
    void old?.dispose();
    model = loaded;
    loadedWithFp16 = state.fp16;
    log('model', `${id} loaded (${formatBytes(loaded.sizeBytes)}, ${loaded.backend})`);
    return true;
  } catch (e) {
    if (loadAbort !== abort) return false;
    void old?.dispose();
    const msg = e instanceof ModelLoadError ? e.message : `Loading failed: ${errorText(e)}`;
    log('load-error', msg);
    showError(msg);
    ui.retry.onclick = () => void retryModel();
    return false;
  } finally {
    if (loadAbort === abort) {
      loadingId = null;
      showProgress(null);
      setBusy(false);
      updateStatus();
    }
  }
}

async function retryCatalogueEntry(id: string) {
  const entry = models.get(id)!;
  try {
    entry.meta = await loadMeta(MODELS_URL, id);
    entry.error = undefined;
    const opt = [...ui.model.options].find((o) => o.value === id);
    if (opt) opt.text = entry.meta.title;
    await retryModel();
  } catch (e) {
    entry.error = errorText(e);
    showError(`Model “${id}” cannot be used: ${entry.error}.`);
  }
}

async function retryModel() {
  showError(null);
  if (await selectModel(state.model)) await generate();
}

function useFp16(meta: ModelMeta): boolean {
  return state.fp16 && !!meta.onnx_fp16;
}

function onBackendChange(e: BackendEvent) {
  log('backend', `${e.from ?? '-'} → ${e.to} (${e.cause}): ${e.reason}`);
  if (e.cause === 'fallback') notify(`Switched to WebAssembly: ${e.reason}.`, 'warn');
  else if (e.cause === 'initial' && e.to === 'wasm' && state.backend === 'webgpu') notify(`${e.reason}.`, 'warn');
  updateStatus();
}

function setBusy(busy: boolean) {
  ui.generate.disabled = busy || !models.get(state.model)?.meta;
  ui.generate.textContent = busy ? 'Working…' : 'Generate';
}

// ---- Generation ---------------------------------------------------------------------------
/** Generate with the current state; coalesces requests made while a run is in flight. */
async function generate(): Promise<void> {
  if (running) { pending = true; return running; }
  running = (async () => {
    do {
      pending = false;
      await generateOnce();
    } while (pending);
  })().finally(() => { running = null; });
  return running;
}

async function generateOnce(): Promise<void> {
  if (!model || loadingId) return;
  const meta = model.meta;
  const my = ++generation;
  setBusy(true);
  try {
    const batch = state.variations;
    const r = await model.generate(state.action, state.seed, batch);
    if (my !== generation) return;
    const layoutChanged = !last || last.motion.batch !== r.motion.batch || last.motion.persons !== r.motion.persons;
    const keep = !!last && player.frames === r.motion.frames;
    last = r;
    selectedSample = Math.min(selectedSample, batch - 1);
    if (layoutChanged) selectedSample = 0;
    player.setClip(r.motion.frames, r.motion.fps, keep);
    ui.scrub.max = String(r.motion.frames - 1);
    renderer?.setMotion(r.motion, model.skeleton, {
      labels: batch > 1 ? r.motion.seeds.map((s) => `seed ${s}`) : [],
      frame: layoutChanged,
    });
    renderer?.setHighlight(batch > 1 ? selectedSample : -1);
    renderer?.setFrame(player.position);
    log('generate', `${meta.id} class ${state.action} seed ${state.seed} ×${batch}: ${r.runMs.toFixed(1)} ms on ${r.backend}`);
    writeUrl();
    updateDownloads();
    syncPlaybar();
  } catch (e) {
    log('generate-error', errorText(e));
    notify(`Generation failed: ${errorText(e)}`, 'error');
  } finally {
    setBusy(false);
    updateStatus();
  }
}

function onStateChange() {
  writeUrl();
  if (ui.auto.checked) void generate();
}

// ---- URL ------------------------------------------------------------------------------------
function writeUrl() {
  const meta = models.get(state.model)?.meta;
  if (!meta) return;
  const q = writeParams(state, meta.classes);
  if (q !== location.search) history.replaceState(null, '', q + location.hash);
}

// ---- Downloads ------------------------------------------------------------------------------
function exportContext(): ExportContext | null {
  if (!model) return null;
  const meta = model.meta;
  const c = meta.classes[last?.motion.classId ?? state.action];
  return {
    modelId: meta.id, modelTitle: meta.title, className: c?.name, classLabel: c?.label,
    skeleton: model.skeleton, limbLengths: meta.limb_lengths,
    attribution: meta.dataset ? [meta.dataset.name, meta.dataset.attribution, meta.dataset.licence ?? meta.dataset.license].filter(Boolean).join(' — ') : undefined,
  };
}

function updateDownloads() {
  const m = last?.motion;
  const enabled = !!m && !!model;
  ui.downloads.querySelectorAll('button').forEach((b) => { b.disabled = !enabled; });
  ui.downloadSample.textContent = m && m.batch > 1 ? `(seed ${m.seeds[selectedSample]})` : '';
  const persons = m?.persons ?? 0;
  if (ui.downloadsBvh.childElementCount !== persons) {
    ui.downloadsBvh.replaceChildren(...Array.from({ length: persons }, (_, p) => {
      const b = document.createElement('button');
      b.type = 'button';
      b.dataset.download = 'bvh';
      b.dataset.person = String(p);
      b.title = `BVH of person ${p + 1} (centimetres, ZXY Euler rotations)`;
      const dot = document.createElement('span');
      dot.className = 'dot';
      dot.style.background = PERSON_COLOURS[p % PERSON_COLOURS.length];
      b.append(dot, persons > 1 ? `BVH P${p + 1}` : 'BVH');
      return b;
    }));
  }
  ui.downloadsBvh.querySelectorAll('button').forEach((b) => { b.disabled = !enabled; });
}

async function download(kind: string, person = 0) {
  const ctx = exportContext();
  const m = last?.motion;
  if (!ctx || !m) return;
  const s = Math.min(selectedSample, m.batch - 1);
  const base = exportBaseName(ctx, m, s);
  try {
    if (kind === 'json') downloadBlob(motionToJson(m, ctx, s), `${base}.json`, 'application/json');
    else if (kind === 'npy') downloadBlob(motionToNpy(m, s) as Uint8Array<ArrayBuffer>, `${base}.npy`, 'application/octet-stream');
    else if (kind === 'bvh') {
      const suffix = m.persons > 1 ? `_person${person + 1}` : '';
      downloadBlob(motionToBvh(m, ctx.skeleton, person, s), `${base}${suffix}.bvh`, 'text/plain');
    } else if (kind === 'glb') {
      downloadBlob(await motionToGlb(m, ctx.skeleton, s, { colours: PERSON_COLOURS }), `${base}.glb`, 'model/gltf-binary');
    }
    log('download', `${kind} ${base}`);
  } catch (e) {
    notify(`Export failed: ${errorText(e)}`, 'error');
  }
}

// ---- Playback UI -----------------------------------------------------------------------------
function syncPlaybar() {
  const f = player.frame;
  ui.scrub.value = String(f);
  ui.frameLabel.textContent = `${f + 1} / ${player.frames}`;
  ui.frameLabel.title = `${(f / player.fps).toFixed(2)} s`;
  const icon = player.playing ? 'pause' : 'play';
  if (ui.play.dataset.icon !== icon) {
    ui.play.dataset.icon = icon;
    ui.play.innerHTML = player.playing
      ? '<svg viewBox="0 0 16 16" width="14" height="14" aria-hidden="true"><path d="M3 2h3.5v12H3zM9.5 2H13v12H9.5z" fill="currentColor"/></svg>'
      : '<svg viewBox="0 0 16 16" width="14" height="14" aria-hidden="true"><path d="M4 2v12l10-6z" fill="currentColor"/></svg>';
  }
  ui.play.setAttribute('aria-label', player.playing ? 'Pause' : 'Play');
}

function setSeed(seed: number, fromUser = true) {
  state.seed = seed;
  ui.seed.value = String(seed);
  ui.seed.removeAttribute('aria-invalid');
  ui.seedMsg.hidden = true;
  if (fromUser) onStateChange();
}

function commitSeedInput() {
  const r = parseSeed(ui.seed.value);
  if (!r.ok) {
    ui.seed.setAttribute('aria-invalid', 'true');
    ui.seedMsg.textContent = r.message;
    ui.seedMsg.hidden = false;
    return;
  }
  const reduced = r.reduced ? r.message : undefined;
  if (r.seed === state.seed && !reduced) { ui.seed.value = String(r.seed); ui.seedMsg.hidden = true; ui.seed.removeAttribute('aria-invalid'); return; }
  setSeed(r.seed);
  if (reduced) { ui.seedMsg.textContent = reduced; ui.seedMsg.hidden = false; }
}

function bindUi() {
  ui.model.addEventListener('change', async () => {
    if (await selectModel(ui.model.value)) onStateChange();
  });
  ui.action.addEventListener('change', () => { state.action = Number(ui.action.value); onStateChange(); });
  const stepAction = (d: number) => {
    const n = ui.action.options.length;
    if (!n) return;
    state.action = (state.action + d + n) % n;
    ui.action.value = String(state.action);
    onStateChange();
  };
  ui.actionPrev.addEventListener('click', () => stepAction(-1));
  ui.actionNext.addEventListener('click', () => stepAction(1));
  ui.seed.addEventListener('change', commitSeedInput);
  ui.seed.addEventListener('keydown', (e) => { if (e.key === 'Enter') { e.preventDefault(); commitSeedInput(); } });
  ui.random.addEventListener('click', () => setSeed(randomSeed()));
  ui.variations.addEventListener('change', () => { state.variations = Number(ui.variations.value); selectedSample = 0; onStateChange(); });
  ui.generate.addEventListener('click', () => { commitSeedInput(); void generate(); });
  ui.backend.addEventListener('change', async () => {
    state.backend = ui.backend.value as BackendChoice;
    writeUrl();
    if (!model) return;
    setBusy(true);
    try {
      const b = await model.setBackend(state.backend);
      if (state.backend !== 'auto' && b !== state.backend) notify(`${state.backend === 'webgpu' ? 'WebGPU' : 'WASM'} is not available here: ${model.backendReason}.`);
      await generate();
    } catch (e) {
      notify(`Could not switch backend: ${errorText(e)}`, 'error');
    } finally {
      setBusy(false);
      updateStatus();
    }
  });
  ui.fp16.addEventListener('change', async () => {
    state.fp16 = ui.fp16.checked;
    if (await selectModel(state.model)) onStateChange();
  });
  ui.downloads.addEventListener('click', (e) => {
    const b = (e.target as HTMLElement).closest('button');
    if (b?.dataset.download) void download(b.dataset.download);
  });
  ui.downloadsBvh.addEventListener('click', (e) => {
    const b = (e.target as HTMLElement).closest('button');
    if (b?.dataset.download) void download('bvh', Number(b.dataset.person));
  });
  ui.labels.addEventListener('click', (e) => {
    const el = (e.target as HTMLElement).closest<HTMLElement>('.figure-label');
    if (!el || !last) return;
    selectedSample = Number(el.dataset.sample);
    renderer?.setHighlight(selectedSample);
    updateDownloads();
  });
  ui.labels.addEventListener('dblclick', (e) => {
    const el = (e.target as HTMLElement).closest<HTMLElement>('.figure-label');
    if (!el || !last) return;
    // Double-click: make that variation the single sample.
    const s = last.motion.seeds[Number(el.dataset.sample)];
    state.variations = 1;
    ui.variations.value = '1';
    setSeed(s);
  });
  ui.play.addEventListener('click', () => { player.toggle(); syncPlaybar(); });
  ui.stepBack.addEventListener('click', () => { player.step(-1); syncPlaybar(); });
  ui.stepFwd.addEventListener('click', () => { player.step(1); syncPlaybar(); });
  ui.scrub.addEventListener('input', () => {
    player.playing = false;
    player.seek(Number(ui.scrub.value));
    renderer?.setFrame(player.position);
    syncPlaybar();
  });
  ui.loop.addEventListener('change', () => { player.loop = ui.loop.checked; });
  ui.speed.addEventListener('change', () => { player.speed = Number(ui.speed.value); });

  window.addEventListener('keydown', (e) => {
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    const t = e.target as HTMLElement;
    const typing = t instanceof HTMLInputElement && t.type === 'text' || t instanceof HTMLSelectElement || t instanceof HTMLTextAreaElement;
    if (typing) return;
    switch (e.key) {
      case ' ':
        if (t instanceof HTMLButtonElement) return; // let Space press the focused button
        e.preventDefault();
        player.toggle();
        syncPlaybar();
        break;
      case 'ArrowLeft':
      case 'ArrowRight':
        if (t instanceof HTMLInputElement && t.type === 'range') return;
        e.preventDefault();
        player.step((e.key === 'ArrowLeft' ? -1 : 1) * (e.shiftKey ? 10 : 1));
        renderer?.setFrame(player.position);
        syncPlaybar();
        break;
      case 'r':
      case 'R':
        e.preventDefault();
        setSeed(randomSeed());
        if (!ui.auto.checked) void generate();
        break;
      case 'g':
      case 'G':
        void generate();
        break;
      case 'f':
      case 'F':
        renderer?.frameCamera();
        break;
      case 'l':
      case 'L':
        ui.loop.checked = !ui.loop.checked;
        player.loop = ui.loop.checked;
        break;
      default:
        return;
    }
  });
}

// ---- Test / automation hook --------------------------------------------------------------------
declare global {
  interface Window { __actformer: ActformerHook }
}

export interface ActformerHook {
  ready: Promise<void>;
  isReady: boolean;
  state: () => AppState & { backendInUse: Backend | null; loading: string | null; error: string | null };
  last: () => null | { modelId: string; classId: number; seeds: number[]; dims: number[]; backend: Backend; runMs: number; joints: number[] };
  generate: (opts?: Partial<Pick<AppState, 'action' | 'seed' | 'variations'>>) => Promise<void>;
  setBackend: (b: BackendChoice) => Promise<Backend | null>;
  /** Time a number of runs at a batch size on the current backend (for `npm run bench`). */
  bench: (batch: number, runs: number) => Promise<{ backend: Backend; msPerRun: number[] }>;
  firstMotionMs: () => number | null;
  /** Destroy the WebGPU device (tests the fall-back to WASM). */
  loseWebGpuDevice: () => Promise<boolean>;
  events: typeof events;
  frame: () => number;
  /** The three.js view (for debugging from the console). */
  renderer: () => MotionRenderer | null;
}

const hook: ActformerHook = {
  ready: Promise.resolve(),
  isReady: false,
  state: () => ({ ...state, backendInUse: model?.backend ?? null, loading: loadingId, error: ui.error.hidden ? null : ui.errorText.textContent }),
  last: () => (last && model ? {
    modelId: model.id, classId: last.motion.classId, seeds: last.motion.seeds, backend: last.backend, runMs: last.runMs,
    dims: [last.motion.batch, last.motion.persons, last.motion.frames, last.motion.numJoints, 3],
    joints: Array.from(last.motion.joints),
  } : null),
  generate: async (opts = {}) => {
    if (opts.action !== undefined) { state.action = opts.action; ui.action.value = String(opts.action); }
    if (opts.seed !== undefined) setSeed(opts.seed, false);
    if (opts.variations !== undefined) { state.variations = opts.variations; ui.variations.value = String(opts.variations); }
    await generate();
    if (running) await running;
  },
  setBackend: async (b) => {
    state.backend = b;
    ui.backend.value = b;
    if (!model) return null;
    const got = await model.setBackend(b);
    updateStatus();
    writeUrl();
    return got;
  },
  bench: async (batch, runs) => {
    if (!model) throw new Error('no model loaded');
    const msPerRun: number[] = [];
    for (let i = 0; i < runs; i++) msPerRun.push((await model.generate(state.action, (state.seed + i) >>> 0, batch)).runMs);
    return { backend: model.backend, msPerRun };
  },
  firstMotionMs: () => firstMotionAt,
  loseWebGpuDevice: async () => {
    const d = await model?.webgpuDevice();
    if (!d) return false;
    d.destroy();
    await d.lost;
    await new Promise((r) => setTimeout(r, 0));
    return true;
  },
  events,
  frame: () => player.frame,
  renderer: () => renderer,
};
window.__actformer = hook;

// ---- Start --------------------------------------------------------------------------------------
async function start() {
  bindUi();
  syncPlaybar();
  const params = readParams(location.search);
  const backendParam = resolveBackend(params.backend);
  // Start fetching the runtime (the build that will be used) while the catalogue loads.
  let runtimeStarted!: () => void;
  const runtimeFetching = new Promise<void>((r) => (runtimeStarted = r));
  void (async () => {
    const t0 = performance.now();
    const gpu = backendParam.value !== 'wasm' && await probeWebGPU();
    log('webgpu-probe', `${gpu ? 'adapter found' : 'no adapter'} (${Math.round(performance.now() - t0)} ms)`);
    const warm = warmUp(gpu ? 'webgpu' : 'wasm');
    void warm.started.then(runtimeStarted);
    await warm.done;
    log('runtime', `onnxruntime ${gpu ? 'WebGPU' : 'WASM'} build initialised`);
  })().catch((e) => log('warmup', `runtime warm-up failed: ${errorText(e)}`)).finally(() => runtimeStarted());
  await loadCatalogue();
  log('catalogue', `${manifestIds.length} models`);
  const usable = manifestIds.filter((id) => models.get(id)?.meta);
  if (usable.length === 0) {
    showError(manifestIds.length ? 'No model could be loaded: every model’s metadata failed to load.' : 'No model is listed in models/manifest.json.');
    ui.retry.onclick = () => location.reload();
    return;
  }
  const notices: string[] = [];
  const m = resolveModel(params.model, manifestIds, usable[0]);
  if (m.notice) notices.push(m.notice);
  state.model = m.value;
  const meta = models.get(state.model)?.meta;
  if (meta) {
    const a = resolveAction(params.action, meta.classes, 0);
    if (a.notice) notices.push(a.notice);
    state.action = a.value;
  }
  const s = resolveSeed(params.seed, randomSeed);
  if (s.notice) notices.push(s.notice);
  state.variations = resolveVariations(params.n).value;
  const nv = resolveVariations(params.n);
  if (nv.notice) notices.push(nv.notice);
  if (backendParam.notice) notices.push(backendParam.notice);
  state.backend = backendParam.value;
  state.fp16 = params.fp16 !== '0';
  ui.backend.value = state.backend;
  ui.fp16.checked = state.fp16;
  ui.variations.value = String(state.variations);
  setSeed(s.value, false);
  for (const n of notices) notify(n, 'warn');
  ui.seed.title = `A whole number 0 … ${UINT32_MAX}`;

  const loading = selectModel(state.model);
  // The WebGL set-up and the first frame's shader compile block the main thread for a while
  // (hundreds of ms with a software GL): start them once the model and runtime downloads are
  // under way, so that the network and the WASM compile overlap them. Starting them earlier
  // held the WebGPU probe's answer, and with it the runtime download, behind them (~300 ms).
  await Promise.race([runtimeFetching, new Promise((r) => setTimeout(r, 1000))]);
  initRenderer();
  log('renderer', 'ready');
  void renderer?.prepare().catch(() => undefined).finally(() => {
    log('renderer', 'shaders compiled');
    startRenderLoop();
  });
  if (await loading) await generate();
  startRenderLoop();
  hook.isReady = true;
}

hook.ready = start().catch((e) => {
  log('fatal', errorText(e));
  console.error(e);
});
