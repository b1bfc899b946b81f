/**
 * The app: model/action/seed controls, generation, playback, variations, downloads, URL state,
 * error handling. The library lives in src/; this file only wires it to the page.
 */
import {
  AppController, Catalogue, describeModel, exportContext, initialState, layoutChanged, storageMemory, type CatalogueEntry,
  type ShownResult,
} from '../src/app';
import {
  exportBaseName, downloadBlob, motionToBvh, motionToGlb, motionToJson, motionToNpy, type ExportContext,
} from '../src/exporters';
import {
  ActFormerModel, errorText, formatBytes, loadManifest, loadMeta,
  type Backend, type BackendChoice, type ModelMeta, type Progress,
} from '../src/model';
import { parseSeed, randomSeed, UINT32_MAX } from '../src/noise';
import { Player } from '../src/player';
import { canEncodeFrames, CanvasRecorder, encodeWebM, webmType } from '../src/recorder';
import { zipStore, type ZipEntry } from '../src/zip';
import { MotionRenderer, probeWebGL, VIEW_PRESETS, WebGLUnavailableError, type DrawQuality, type ViewPreset } from '../src/renderer';
import {
  DEFAULT_SEQUENCE_OPTIONS, formatSequence, parseSequence, SequenceError, sequenceLength, type SequenceStep,
} from '../src/sequence';
import { PERSON_COLOURS } from '../src/skeleton';
import type { ActformerHook } from '../src/hook';
import { readParams, resolveBackend, writeParams } from '../src/state';
import { createJsSession, prestartJsWorker } from './js-runtime';
import { getOrt, numThreads, ortReady, probeWebGPU, warmUp } from './ort';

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
  downloadsAll: $('downloads-all'),
  rigNames: $<HTMLInputElement>('rig-names'),
  downloadSample: $('download-sample'),
  backend: $<HTMLSelectElement>('backend'),
  drawing: $<HTMLSelectElement>('drawing'),
  fp16Row: $('fp16-row'),
  fp16: $<HTMLInputElement>('fp16'),
  canvas: $<HTMLCanvasElement>('view'),
  viewport: $('viewport'),
  labels: $('labels'),
  notices: $('notices'),
  stale: $('stale'),
  staleText: $('stale-text'),
  staleGenerate: $<HTMLButtonElement>('stale-generate'),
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
  viewPreset: $<HTMLSelectElement>('view-preset'),
  follow: $<HTMLInputElement>('follow'),
  statusBackend: $('status-backend'),
  statusTime: $('status-time'),
  statusSize: $('status-size'),
  credit: $('credit'),
  seqSteps: $('seq-steps'),
  seqLength: $('seq-length'),
  seqAdd: $<HTMLButtonElement>('seq-add'),
  seqClear: $<HTMLButtonElement>('seq-clear'),
  seqText: $<HTMLInputElement>('seq-text'),
  seqMsg: $('seq-msg'),
  seqLoop: $<HTMLInputElement>('seq-loop'),
  seqInPlace: $<HTMLInputElement>('seq-inplace'),
  seqFeet: $<HTMLInputElement>('seq-feet'),
};

// ---- State ---------------------------------------------------------------------------------
const catalogue = new Catalogue();
let selectedSample = 0;
let renderer: MotionRenderer | null = null;
const player = new Player();
let firstMotionAt: number | null = null;
const events: { t: number; kind: string; text: string }[] = [];

function log(kind: string, text: string) {
  events.push({ t: Math.round(performance.now() - t0), kind, text });
  if (events.length > 200) events.shift();
}

function safeLocalStorage(): Storage | null {
  try {
    return window.localStorage;
  } catch {
    return null;  // storage disabled (privacy settings): measure on every visit
  }
}

const app = new AppController(catalogue, (req) => ActFormerModel.load({
  baseUrl: MODELS_URL, getOrt, numThreads: numThreads(), createJsSession, ...req,
  // once onnxruntime is loaded (a later model switch), opening a session on it beats the JS runtime
  jsFirst: req.jsFirst && !ortReady(),
}), {
  busy: (busy) => { setBusy(busy); updateStale(); },
  progress: (p, file) => showProgress(p, file),
  model: () => updateStatus(),
  result: (r, previous) => showResult(r, previous),
  error: (message, retry) => {
    showError(message);
    if (message && retry) ui.retry.onclick = retry;
  },
  notice: (text, level) => notify(text, level),
  backend: () => updateStatus(),
  trial: () => updateStatus(),
  log,
}, storageMemory(safeLocalStorage()));
const state = app.state;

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

const BACKEND_NAMES: Record<Backend, string> = { webgpu: 'WebGPU', wasm: 'WASM', js: 'JS' };

// ---- Status line --------------------------------------------------------------------------
function updateStatus() {
  const { model, last } = app;
  const b = model?.backend;
  ui.statusBackend.textContent = b ? BACKEND_NAMES[b] : '—';
  ui.statusBackend.className = `chip ${b ?? ''}`;
  const t = app.trial;
  const timings = t?.wasmMs !== undefined ? ` Measured on this device: WASM ${t.wasmMs.toFixed(1)} ms, WebGPU ${t.webgpuMs?.toFixed(1)} ms per run.` : '';
  ui.statusBackend.title = model ? `Inference backend: ${model.backendReason}.${timings}` : 'Inference backend';
  const auto = [...ui.backend.options].find((o) => o.value === 'auto');
  if (auto) auto.text = t ? `Auto (${t.chosen === 'webgpu' ? 'WebGPU' : 'WASM'}, measured)` : 'Auto (the faster, measured)';
  if (auto) auto.title = t ? `${t.reason}.${timings}` : 'WASM first; WebGPU is timed in the background and used only when faster';
  if (last?.sequence) {
    const q = last.sequence;
    ui.statusTime.textContent = `${last.ms.toFixed(0)} ms for ${q.steps.length} step${q.steps.length > 1 ? 's' : ''}${q.complete ? '' : '…'}`;
    ui.statusTime.title = `Sequence: ${q.runs ?? 0} model runs took ${last.runMs.toFixed(0)} ms; composing included, ${last.ms.toFixed(0)} ms from the request`;
  } else if (last) {
    const n = last.motion.batch;
    ui.statusTime.textContent = `${last.runMs.toFixed(1)} ms${n > 1 ? ` for ${n} (${(last.runMs / n).toFixed(1)} ms each)` : ''}`;
    ui.statusTime.title = `Inference time of the last run (noise + run: ${last.ms.toFixed(1)} ms)`;
  } else ui.statusTime.textContent = '—';
  ui.statusSize.textContent = model ? `${formatBytes(model.sizeBytes)}${model.fp16 ? ' fp16' : ''}` : '—';
}

// ---- Renderer ------------------------------------------------------------------------------
const DRAWING_KEY = 'actformer.drawing';
let softwareGl = false;

/** The drawing quality for a choice: automatic is fast where WebGL is drawn in software. */
function drawQuality(choice: string): DrawQuality {
  return choice === 'fast' || choice === 'detailed' ? choice : softwareGl ? 'fast' : 'detailed';
}

function initRenderer() {
  const t = performance.now();
  const gl = probeWebGL();
  const probeMs = performance.now() - t;
  if (!gl) {
    showNoWebgl('This page draws the figures with WebGL2, which this browser or device does not provide (it may be disabled, or the GPU is blocklisted). You can still generate motion and download it.');
    return;
  }
  softwareGl = gl.software;
  const choice = safeLocalStorage()?.getItem(DRAWING_KEY) ?? 'auto';
  ui.drawing.value = ['auto', 'detailed', 'fast'].includes(choice) ? choice : 'auto';
  const quality = drawQuality(ui.drawing.value);
  labelAutoDrawing();
  try {
    renderer = new MotionRenderer(ui.canvas, { labelLayer: ui.labels, quality });
  } catch (e) {
    showNoWebgl(e instanceof WebGLUnavailableError ? e.message : `The 3D view could not start: ${errorText(e)}`);
    return;
  }
  log('renderer', `${quality} drawing (${gl.name || 'unnamed WebGL renderer'}${gl.software ? ', software' : ''}); probe ${Math.round(probeMs)} ms, set-up ${Math.round(performance.now() - t - probeMs)} ms`);
  ui.canvas.addEventListener('webglcontextlost', (e) => {
    e.preventDefault();
    notify('The WebGL context was lost; the view resumes when the browser restores it.', 'warn');
  });
}

function labelAutoDrawing() {
  const auto = [...ui.drawing.options].find((o) => o.value === 'auto');
  if (auto) auto.textContent = `Auto (${softwareGl ? 'fast: this browser draws without a GPU' : 'detailed'})`;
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
    if (drawingFrameByFrame) return;  // a recording draws the frames itself; the live view would starve its encoder
    const last = app.last;
    if (last) {
      const before = player.frame;
      r.setFrame(player.tick(dt));
      if (player.frame !== before || !player.playing) syncPlaybar();
    }
    const renderStart = performance.now();
    if (last) r.render();
    else r.renderIfChanged();
    recording?.copyFrame();
    recordingDone?.();
    if (last && firstMotionAt === null) {
      firstMotionAt = performance.now();
      performance.mark('actformer:first-motion');
      log('first-motion', `${Math.round(firstMotionAt - t0)} ms after script start, ${Math.round(firstMotionAt)} ms after navigation (its frame took ${Math.round(firstMotionAt - renderStart)} ms)`);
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
  let ids: string[];
  try {
    ids = (await loadManifest(MODELS_URL)).models;
  } catch (e) {
    showError(`The model list could not be loaded: ${errorText(e)}`);
    ui.retry.onclick = () => location.reload();
    throw e;
  }
  catalogue.ids.push(...ids);
  await Promise.all(ids.map(async (id) => {
    const entry: CatalogueEntry = { id };
    catalogue.entries.set(id, entry);
    try {
      entry.meta = await loadMeta(MODELS_URL, id);
    } catch (e) {
      entry.error = errorText(e);
    }
  }));
  ui.model.replaceChildren(...ids.map((id) => {
    const m = catalogue.entries.get(id)!;
    const o = new Option(m.meta ? `${m.meta.title}` : `${id} (unavailable)`, id);
    if (m.meta) o.title = `${m.meta.persons} person${m.meta.persons > 1 ? 's' : ''}, ${m.meta.classes.length} actions`;
    return o;
  }));
  ui.model.disabled = ids.length === 0;
}

function fillActions(meta: ModelMeta) {
  ui.action.replaceChildren(...meta.classes.map((c) => new Option(c.label || c.name, String(c.index))));
  ui.action.disabled = false;
  // with one action there is nothing to step through
  ui.actionPrev.disabled = ui.actionNext.disabled = meta.classes.length < 2;
  ui.action.value = String(state.action);
}

function showModelInfo(meta: ModelMeta) {
  const text = describeModel(meta);
  ui.modelInfo.textContent = text.info;
  ui.modelInfo.title = text.infoTitle;
  ui.credit.textContent = text.credit;
  ui.fp16Row.hidden = !meta.onnx_fp16;
  if (meta.onnx_fp16) {
    const diff = meta.onnx_fp16.max_abs_diff_m;
    ui.fp16Row.title = `${formatBytes(meta.onnx_fp16.bytes)} instead of ${formatBytes(meta.onnx.bytes)}${diff !== undefined ? `; differs by at most ${(diff * 1000).toFixed(2)} mm` : ''}`;
  }
}

/** Show the model's controls and words at once, then load it (the controller cancels older loads). */
async function selectModel(id: string): Promise<boolean> {
  ui.model.value = id;
  const meta = catalogue.meta(id);
  if (meta) {
    if (state.action >= meta.classes.length) state.action = 0;
    fillActions(meta);
    showModelInfo(meta);
    if (state.sequence) {
      try {
        parseSequence(state.sequence, meta.classes, meta.frames);
      } catch (e) {
        notify(`The sequence does not fit ${meta.title}: ${errorText(e)} Back to single clips.`, 'warn');
        state.sequence = '';
      }
    }
    renderSequence();
  }
  const ok = await app.selectModel(id);
  if (!meta) ui.retry.onclick = () => void retryCatalogueEntry(id);
  return ok;
}

async function retryCatalogueEntry(id: string) {
  const entry = catalogue.entries.get(id)!;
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
  if (await selectModel(state.model)) await app.generate();
}

function setBusy(busy: boolean) {
  ui.generate.disabled = busy || !catalogue.meta(state.model);
  ui.generate.textContent = busy ? 'Working…' : 'Generate';
}

// ---- Generation ---------------------------------------------------------------------------
function generate(): Promise<void> {
  return app.generate();
}

/** A new motion: keep the playback position when the clip length allows, redraw, update URL and downloads. */
function showResult(r: ShownResult, previous: ShownResult | null) {
  const model = app.model!;
  // a sequence grows step by step: keep playing from where it is, frame the camera once it is whole
  if (r.sequence) sequenceShownAt.push(performance.now());
  const growing = !!r.sequence && previous?.sequence?.text === r.sequence.text && previous.sequence.complete === false;
  const frameWhole = !!r.sequence?.complete && framedSequence !== r.sequence.text;
  if (r.sequence?.complete) framedSequence = r.sequence.text;
  if (!r.sequence) framedSequence = null;
  const relaid = layoutChanged(previous, r) || frameWhole;
  const keep = growing || (!!previous && player.frames === r.motion.frames);
  const batch = r.motion.batch;
  selectedSample = relaid ? 0 : Math.min(selectedSample, batch - 1);
  player.setClip(r.motion.frames, r.motion.fps, keep);
  ui.scrub.max = String(r.motion.frames - 1);
  showChosenSeeds(r);
  renderer?.setMotion(r.motion, model.skeleton, {
    labels: batch > 1 ? r.motion.seeds.map((s) => `seed ${s}`) : [],
    frame: relaid,
  });
  renderer?.setHighlight(batch > 1 ? selectedSample : -1);
  renderer?.setFrame(player.position);
  writeUrl();
  updateDownloads();
  syncPlaybar();
  updateStatus();
  updateStale();
}

let framedSequence: string | null = null;
/** When each part of a sequence reached the view (the bench reads it through the hook). */
let sequenceShownAt: number[] = [];

function onStateChange() {
  writeUrl();
  // in a sequence the action and variations controls only prepare the next step
  const unchanged = state.sequence !== '' && app.last?.sequence && app.staleReason() === null;
  if (ui.auto.checked && !unchanged) void generate();
  updateStale();
}

// ---- Sequence editor ------------------------------------------------------------------------------
function currentSteps(): SequenceStep[] {
  const meta = catalogue.meta(state.model);
  if (!meta || !state.sequence) return [];
  try {
    return parseSequence(state.sequence, meta.classes, meta.frames);
  } catch {
    return [];
  }
}

/** Make `steps` the sequence (none: back to single clips), redraw the editor and regenerate. */
function commitSteps(steps: SequenceStep[]) {
  const meta = catalogue.meta(state.model);
  if (!meta) return;
  state.sequence = formatSequence(steps, meta.classes);
  if (state.sequence) { state.variations = 1; ui.variations.value = '1'; }
  ui.seqMsg.hidden = true;
  ui.seqText.removeAttribute('aria-invalid');
  renderSequence();
  onStateChange();
}

/** The editor's rows, length and options from the state. */
function renderSequence() {
  const meta = catalogue.meta(state.model);
  const steps = currentSteps();
  ui.seqSteps.replaceChildren(...steps.map((step, i) => {
    const li = document.createElement('li');
    li.dataset.index = String(i);
    const action = document.createElement('select');
    action.className = 'seq-action';
    action.setAttribute('aria-label', `Step ${i + 1} action`);
    action.append(...(meta?.classes ?? []).map((c) => new Option(c.label || c.name, String(c.index))));
    action.value = String(step.action);
    const seed = document.createElement('input');
    seed.type = 'text';
    seed.className = 'seq-seed';
    seed.inputMode = 'numeric';
    seed.value = step.seed === null ? '' : String(step.seed);
    seed.placeholder = 'auto';
    seed.title = 'Seed of this step; empty = the candidate that fits the step before best';
    seed.setAttribute('aria-label', `Step ${i + 1} seed`);
    const frames = document.createElement('input');
    frames.type = 'number';
    frames.className = 'seq-frames';
    frames.min = String(2 * DEFAULT_SEQUENCE_OPTIONS.blend);
    frames.max = String(meta?.frames ?? 60);
    frames.value = step.frames === null ? '' : String(step.frames);
    frames.placeholder = String((meta?.frames ?? 60) - DEFAULT_SEQUENCE_OPTIONS.tail);
    frames.title = 'Frames of this step\'s clip';
    frames.setAttribute('aria-label', `Step ${i + 1} frames`);
    const button = (label: string, title: string, act: string, disabled = false) => {
      const b = document.createElement('button');
      b.type = 'button';
      b.textContent = label;
      b.title = title;
      b.dataset.act = act;
      b.disabled = disabled;
      b.setAttribute('aria-label', `${title} (step ${i + 1})`);
      return b;
    };
    li.append(action, seed, frames, button('↑', 'Move up', 'up', i === 0), button('↓', 'Move down', 'down', i === steps.length - 1), button('×', 'Remove', 'remove'));
    return li;
  }));
  ui.seqClear.disabled = steps.length === 0;
  ui.variations.disabled = steps.length > 0;
  ui.seqAdd.textContent = steps.length ? '+ Add step' : '+ Start a sequence';
  ui.seqAdd.title = steps.length
    ? 'Add the action above as the next step (its seed is chosen to fit the step before)'
    : 'Start a sequence with the clip on screen as its first step';
  if (document.activeElement !== ui.seqText) ui.seqText.value = state.sequence;
  ui.seqLoop.checked = state.seqLoop;
  ui.seqInPlace.checked = state.seqInPlace;
  ui.seqFeet.checked = state.seqFeet;
  if (meta && steps.length) {
    const n = sequenceLength(steps, meta.frames, { ...DEFAULT_SEQUENCE_OPTIONS, loop: state.seqLoop });
    ui.seqLength.textContent = `${steps.length} step${steps.length > 1 ? 's' : ''} · ${(n / meta.fps).toFixed(1)} s`;
  } else ui.seqLength.textContent = '— actions one after another, as one motion';
  if (app.last) showChosenSeeds(app.last);
}

/** Unpinned steps show the seed the candidate search chose. */
function showChosenSeeds(r: ShownResult) {
  const chosen = r.sequence?.text === state.sequence ? r.sequence.steps : [];
  ui.seqSteps.querySelectorAll<HTMLInputElement>('.seq-seed').forEach((el, i) => {
    const c = chosen[i];
    // an unpinned step shows the seed the seam search chose, greyed (type one to pin it)
    el.placeholder = c && !c.pinned ? String(c.seed) : 'auto';
    el.title = c && !c.pinned
      ? `Seed ${c.seed}, chosen among the candidates as the best fit after the step before; type a seed to pin one`
      : 'Seed of this step; empty = the candidate that fits the step before best';
  });
}

function editStep(li: HTMLElement, target: HTMLElement) {
  const steps = currentSteps();
  const i = Number(li.dataset.index);
  const step = steps[i];
  if (!step) return;
  const meta = catalogue.meta(state.model)!;
  if (target.classList.contains('seq-action')) step.action = Number((target as HTMLSelectElement).value);
  else if (target.classList.contains('seq-seed')) {
    const v = (target as HTMLInputElement).value.trim();
    const r = v === '' || v === '*' ? null : parseSeed(v);
    if (r && !r.ok) { seqError(`Step ${i + 1}: ${r.message}`); return; }
    step.seed = r ? r.seed : null;
  } else if (target.classList.contains('seq-frames')) {
    const v = (target as HTMLInputElement).value.trim();
    const n = Number(v);
    const lo = 2 * DEFAULT_SEQUENCE_OPTIONS.blend;
    if (v !== '' && !(Number.isInteger(n) && n >= lo && n <= meta.frames)) { seqError(`Step ${i + 1}: frames must be ${lo} to ${meta.frames}.`); return; }
    step.frames = v === '' ? null : n;
  }
  commitSteps(steps);
}

function seqError(text: string) {
  ui.seqMsg.textContent = text;
  ui.seqMsg.hidden = false;
  log('sequence-input', text);
}

/** Typed sequence text: applied when it reads; otherwise say why and keep what plays. */
function commitSequenceText() {
  const meta = catalogue.meta(state.model);
  if (!meta) return;
  const text = ui.seqText.value.trim();
  if (text === '') { commitSteps([]); return; }
  try {
    const steps = parseSequence(text, meta.classes, meta.frames);
    commitSteps(steps);
  } catch (e) {
    ui.seqText.setAttribute('aria-invalid', 'true');
    seqError(e instanceof SequenceError ? e.message : errorText(e));
  }
}

function bindSequence() {
  ui.seqAdd.addEventListener('click', () => {
    const steps = currentSteps();
    // the first step is the clip on screen; later ones choose the seed that fits best
    steps.push({ action: state.action, seed: steps.length ? null : state.seed, frames: null });
    commitSteps(steps);
  });
  ui.seqClear.addEventListener('click', () => commitSteps([]));
  ui.seqSteps.addEventListener('change', (e) => {
    const t = e.target as HTMLElement;
    const li = t.closest<HTMLElement>('li');
    if (li) editStep(li, t);
  });
  ui.seqSteps.addEventListener('click', (e) => {
    const b = (e.target as HTMLElement).closest<HTMLButtonElement>('button[data-act]');
    const li = b?.closest<HTMLElement>('li');
    if (!b || !li) return;
    const steps = currentSteps();
    const i = Number(li.dataset.index);
    if (b.dataset.act === 'remove') steps.splice(i, 1);
    else {
      const j = b.dataset.act === 'up' ? i - 1 : i + 1;
      if (j < 0 || j >= steps.length) return;
      [steps[i], steps[j]] = [steps[j], steps[i]];
    }
    commitSteps(steps);
  });
  ui.seqText.addEventListener('change', commitSequenceText);
  ui.seqText.addEventListener('keydown', (e) => { if (e.key === 'Enter') { e.preventDefault(); commitSequenceText(); } });
  const option = (el: HTMLInputElement, key: 'seqLoop' | 'seqInPlace' | 'seqFeet') => el.addEventListener('change', () => {
    state[key] = el.checked;
    renderSequence();
    if (state.sequence) onStateChange();
    else writeUrl();
  });
  option(ui.seqLoop, 'seqLoop');
  option(ui.seqInPlace, 'seqInPlace');
  option(ui.seqFeet, 'seqFeet');
}

/** Mark the view when it shows other motion than the controls and the URL say (and why). */
function updateStale() {
  const loading = app.loadingId !== null && app.last !== null;
  // while generate-on-change is producing the new motion, the old one is about to be replaced
  const reason = ui.auto.checked && app.generating ? null : app.staleReason();
  const text = loading && app.shown?.model !== app.loadingId
    ? `Showing the previous model's motion while ${catalogue.meta(app.loadingId!)?.title ?? app.loadingId} loads.`
    : reason;
  ui.stale.hidden = !text;
  ui.staleText.textContent = text ?? '';
  ui.staleGenerate.hidden = loading;
  ui.stale.title = text ? 'The downloads export the motion on screen.' : '';
}

// ---- URL ------------------------------------------------------------------------------------
function writeUrl() {
  const meta = catalogue.meta(state.model);
  if (!meta) return;
  const q = writeParams(state, meta.classes);
  if (q !== location.search) history.replaceState(null, '', q + location.hash);
}

// ---- Downloads ------------------------------------------------------------------------------
function currentExportContext(): ExportContext | null {
  const { model, last } = app;
  return model ? exportContext(model, last?.motion.classId ?? state.action, last?.sequence) : null;
}

function updateDownloads() {
  const m = app.last?.motion;
  // a sequence is exported whole: wait for its last step
  const enabled = !!m && !!app.model && app.last?.sequence?.complete !== false;
  ui.downloads.querySelectorAll('button').forEach((b) => {
    const needsView = b.dataset.download === 'webm' ? !renderer || !webmType() : b.dataset.download === 'gif' ? !renderer : false;
    b.disabled = !enabled || needsView;
  });
  ui.downloadsAll.hidden = !m || m.batch < 2;
  ui.downloadsAll.querySelectorAll('button').forEach((b) => { b.disabled = !enabled; });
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
  const ctx = currentExportContext();
  const m = app.last?.motion;
  if (!ctx || !m) return;
  const s = Math.min(selectedSample, m.batch - 1);
  const base = exportBaseName(ctx, m, s);
  const naming = ui.rigNames.checked ? 'mixamo' as const : 'skeleton' as const;
  const bvhName = (b: string, p: number) => `${b}${m.persons > 1 ? `_person${p + 1}` : ''}${naming === 'mixamo' ? '_mixamo' : ''}.bvh`;
  const glbName = (b: string) => `${b}${naming === 'mixamo' ? '_mixamo' : ''}.glb`;
  try {
    if (kind === 'json') downloadBlob(motionToJson(m, ctx, s), `${base}.json`, 'application/json');
    else if (kind === 'npy') downloadBlob(motionToNpy(m, s) as Uint8Array<ArrayBuffer>, `${base}.npy`, 'application/octet-stream');
    else if (kind === 'bvh') {
      downloadBlob(motionToBvh(m, ctx.skeleton, person, s, { naming }), bvhName(base, person), 'text/plain');
    } else if (kind === 'webm') {
      await recordVideo(base);
      return;
    } else if (kind === 'gif') {
      await recordGif(base);
      return;
    } else if (kind === 'glb') {
      downloadBlob(await motionToGlb(m, ctx.skeleton, s, { colours: PERSON_COLOURS, naming }), glbName(base), 'model/gltf-binary');
    } else if (kind === 'zip') {
      // every variation: its JSON, NPY, GLB and a BVH per person
      const enc = new TextEncoder();
      const files: ZipEntry[] = [];
      for (let b = 0; b < m.batch; b++) {
        const name = exportBaseName(ctx, m, b);
        files.push({ name: `${name}.json`, data: enc.encode(motionToJson(m, ctx, b)) });
        files.push({ name: `${name}.npy`, data: motionToNpy(m, b) });
        files.push({ name: glbName(name), data: new Uint8Array(await motionToGlb(m, ctx.skeleton, b, { colours: PERSON_COLOURS, naming })) });
        for (let p = 0; p < m.persons; p++) files.push({ name: bvhName(name, p), data: enc.encode(motionToBvh(m, ctx.skeleton, p, b, { naming })) });
      }
      const zipName = `${base.replace(/_seed\d+$/, '')}_seeds${m.seeds[0]}-${m.seeds[m.batch - 1]}.zip`;
      downloadBlob(zipStore(files) as Uint8Array<ArrayBuffer>, zipName, 'application/zip');
    }
    log('download', `${kind} ${base}`);
  } catch (e) {
    notify(`Export failed: ${errorText(e)}`, 'error');
  }
}

/**
 * Download the view as a WebM video of the whole clip (or sequence): frame by frame with WebCodecs
 * where the browser has it (every frame, exact duration, however slowly the page draws), else a
 * real-time MediaRecorder capture of one pass from the first frame.
 */
async function recordVideo(base: string) {
  if (!renderer) { notify('There is no 3D view to record (WebGL is unavailable).', 'error'); return; }
  const r = renderer;
  const button = ui.downloads.querySelector<HTMLButtonElement>('[data-download="webm"]')!;
  button.disabled = true;
  button.textContent = 'Recording…';
  const fps = player.fps * player.speed;
  const seconds = player.frames / fps;
  try {
    if (canEncodeFrames()) {
      const t0 = performance.now();
      const { blob, codec } = await frameByFrame(r, () => encodeWebM({
        width: ui.canvas.width, height: ui.canvas.height, fps, frames: player.frames,
        draw: (i) => { r.setFrame(i); r.render(); return ui.canvas; },
        onProgress: (done, total) => { button.textContent = `Video ${Math.round((100 * done) / total)}%`; },
      }));
      log('record', `${base}.webm: ${player.frames} frames encoded (${codec}) for a ${seconds.toFixed(2)} s clip, ${blob.size} bytes in ${Math.round(performance.now() - t0)} ms`);
      downloadBlob(blob, `${base}.webm`, 'video/webm');
      return;
    }
    player.seek(0);
    player.playing = true;
    r.setFrame(player.position);
    syncPlaybar();
    const rec = new CanvasRecorder(ui.canvas);
    recording = rec;
    // stop on the first drawn frame past the clip's duration (a timer alone overshoots on a busy page)
    await new Promise<void>((done) => { recordingDone = () => { if (rec.elapsedMs >= seconds * 1000) done(); }; });
    const { blob, ms } = await rec.stop();
    if (!blob.size) throw new Error(`the browser delivered no video data (${rec.frames} frames drawn in ${Math.round(ms)} ms: the page was too busy to draw)`);
    log('record', `${base}.webm: ${Math.round(ms)} ms recorded for a ${seconds.toFixed(2)} s clip, ${blob.size} bytes, ${rec.frames} frames drawn, longest gap ${Math.round(rec.maxGapMs)} ms`);
    downloadBlob(blob, `${base}.webm`, 'video/webm');
  } catch (e) {
    notify(`Recording failed: ${errorText(e)}`, 'error');
  } finally {
    recording = null;
    recordingDone = null;
    button.textContent = 'Video';
    updateDownloads();
  }
}
/**
 * Render the clip frame by frame (every other frame at 30 fps: GIF delays are in 1/100 s) into a
 * GIF of at most 480 px across, with the view's camera, and download it.
 */
async function recordGif(base: string) {
  if (!renderer) { notify('There is no 3D view to record (WebGL is unavailable).', 'error'); return; }
  const r = renderer;
  const button = ui.downloads.querySelector<HTMLButtonElement>('[data-download="gif"]')!;
  button.disabled = true;
  try {
    const { GIFEncoder, quantize, applyPalette } = await import('gifenc');
    const w = Math.min(480, ui.canvas.width), h = Math.round((w * ui.canvas.height) / ui.canvas.width);
    const copy = document.createElement('canvas');
    copy.width = w;
    copy.height = h;
    const ctx = copy.getContext('2d', { willReadFrequently: true })!;
    const step = player.fps > 20 ? 2 : 1;
    const delay = Math.round((1000 * step) / player.fps);
    const gif = GIFEncoder();
    const t0 = performance.now();
    let frames = 0;
    await frameByFrame(r, async () => {
      for (let t = 0; t < player.frames; t += step) {
        r.setFrame(t);
        r.render();
        ctx.drawImage(ui.canvas, 0, 0, w, h);  // same task as the draw: the buffer is still there
        const { data } = ctx.getImageData(0, 0, w, h);
        const palette = quantize(data, 256, { format: 'rgb444' });
        gif.writeFrame(applyPalette(data, palette, 'rgb444'), w, h, { palette, delay });
        frames++;
        if (frames % 8 === 0) {
          button.textContent = `GIF ${Math.round((100 * t) / player.frames)}%`;
          await new Promise((ok) => setTimeout(ok, 0));
        }
      }
    });
    gif.finish();
    const bytes = gif.bytes();
    log('record', `${base}.gif: ${frames} frames, ${w}×${h}, ${delay} ms each, ${bytes.length} bytes in ${Math.round(performance.now() - t0)} ms`);
    downloadBlob(bytes as Uint8Array<ArrayBuffer>, `${base}.gif`, 'image/gif');
  } catch (e) {
    notify(`GIF recording failed: ${errorText(e)}`, 'error');
  } finally {
    button.textContent = 'GIF';
    updateDownloads();
  }
}

/** A recording is drawing the clip frame by frame: the live render loop stands still meanwhile. */
let drawingFrameByFrame = false;

/**
 * Give the view to a recording that draws the clip frame by frame (GIF, WebCodecs video): playback
 * paused and the live render loop standing still while it runs, then the user's frame and play
 * state back as they were.
 */
async function frameByFrame<T>(r: MotionRenderer, record: () => Promise<T>): Promise<T> {
  const wasPlaying = player.playing, position = player.position;
  player.playing = false;
  drawingFrameByFrame = true;
  try {
    return await record();
  } finally {
    drawingFrameByFrame = false;
    player.position = position;
    player.playing = wasPlaying;
    r.setFrame(position);
  }
}
/** The recording in progress: the render loop copies each drawn frame into it. */
let recording: CanvasRecorder | null = null;
/** Called by the render loop after each recorded frame: resolves the recording once it is long enough. */
let recordingDone: (() => void) | null = null;

// ---- Playback UI -----------------------------------------------------------------------------
function syncPlaybar() {
  const f = player.frame;
  const steps = app.last?.sequence?.steps;
  if (steps) {
    let playing = 0;
    steps.forEach((s, i) => { if (s.start <= f) playing = i; });
    ui.seqSteps.querySelectorAll('li').forEach((li, i) => { li.classList.toggle('playing', i === playing); });
  }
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
  bindSequence();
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
  ui.staleGenerate.addEventListener('click', () => void generate());
  ui.drawing.addEventListener('change', () => {
    safeLocalStorage()?.setItem(DRAWING_KEY, ui.drawing.value);
    renderer?.setQuality(drawQuality(ui.drawing.value));
  });
  ui.backend.addEventListener('change', async () => {
    state.backend = ui.backend.value as BackendChoice;
    writeUrl();
    const model = app.model;
    if (!model) return;
    setBusy(true);
    try {
      const b = await app.setBackend(state.backend);
      if (state.backend !== 'auto' && b !== state.backend) notify(`${BACKEND_NAMES[state.backend]} is not available here: ${model.backendReason}.`);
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
  ui.downloadsAll.addEventListener('click', (e) => {
    const b = (e.target as HTMLElement).closest('button');
    if (b?.dataset.download) void download(b.dataset.download);
  });
  ui.downloadsBvh.addEventListener('click', (e) => {
    const b = (e.target as HTMLElement).closest('button');
    if (b?.dataset.download) void download('bvh', Number(b.dataset.person));
  });
  ui.labels.addEventListener('click', (e) => {
    const el = (e.target as HTMLElement).closest<HTMLElement>('.figure-label');
    if (!el || !app.last) return;
    selectedSample = Number(el.dataset.sample);
    renderer?.setHighlight(selectedSample);
    updateDownloads();
  });
  ui.labels.addEventListener('dblclick', (e) => {
    const el = (e.target as HTMLElement).closest<HTMLElement>('.figure-label');
    if (!el || !app.last) return;
    // Double-click: make that variation the single sample.
    const s = app.last.motion.seeds[Number(el.dataset.sample)];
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
  ui.viewPreset.addEventListener('change', () => renderer?.setView(ui.viewPreset.value as ViewPreset));
  ui.follow.addEventListener('change', () => renderer?.setFollow(ui.follow.checked));

  window.addEventListener('keydown', (e) => {
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    const t = e.target as HTMLElement;
    const typing = t instanceof HTMLInputElement && !['range', 'checkbox'].includes(t.type) || t instanceof HTMLSelectElement || t instanceof HTMLTextAreaElement;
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
      case 'v':
      case 'V': {
        const next = VIEW_PRESETS[(VIEW_PRESETS.indexOf(ui.viewPreset.value as ViewPreset) + 1) % VIEW_PRESETS.length];
        ui.viewPreset.value = next;
        renderer?.setView(next);
        break;
      }
      case 'c':
      case 'C':
        ui.follow.checked = !ui.follow.checked;
        renderer?.setFollow(ui.follow.checked);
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
// Installed only when the page is opened with the flag set before its scripts run (the browser
// tests and `npm run bench` do it with an init script): production pages expose nothing.
const hook: ActformerHook = {
  ready: Promise.resolve(),
  isReady: false,
  state: () => ({ ...state, backendInUse: app.model?.backend ?? null, loading: app.loadingId, error: ui.error.hidden ? null : ui.errorText.textContent }),
  last: () => {
    const { model, last } = app;
    return last && model ? {
      modelId: model.id, classId: last.motion.classId, seeds: last.motion.seeds, backend: last.backend, runMs: last.runMs,
      dims: [last.motion.batch, last.motion.persons, last.motion.frames, last.motion.numJoints, 3],
      joints: Array.from(last.motion.joints),
      sequence: last.sequence && {
        text: last.sequence.text, complete: last.sequence.complete,
        steps: last.sequence.steps.map((s) => ({ action: s.action, seed: s.seed, frames: s.frames, start: s.start, pinned: s.pinned })),
      },
    } : null;
  },
  generate: async (opts = {}) => {
    if (opts.action !== undefined) { state.action = opts.action; ui.action.value = String(opts.action); }
    if (opts.seed !== undefined) setSeed(opts.seed, false);
    if (opts.variations !== undefined) { state.variations = opts.variations; ui.variations.value = String(opts.variations); }
    await generate();
    await app.idle();
  },
  setBackend: async (b) => {
    ui.backend.value = b;
    const got = await app.setBackend(b);
    updateStatus();
    writeUrl();
    return got;
  },
  bench: async (batch, runs) => {
    const model = app.model;
    if (!model) throw new Error('no model loaded');
    const msPerRun: number[] = [];
    for (let i = 0; i < runs; i++) msPerRun.push((await model.generate(state.action, (state.seed + i) >>> 0, batch)).runMs);
    return { backend: model.backend, msPerRun };
  },
  timeSequence: async (text) => {
    state.sequence = text;
    state.variations = 1;
    renderSequence();
    writeUrl();
    sequenceShownAt = [];
    const t = performance.now();
    await generate();
    await app.idle();
    const done = app.last?.sequence?.text === text && app.last.sequence.complete;
    if (!done) throw new Error(`the sequence ${text} was not composed`);
    return { firstMs: sequenceShownAt[0] - t, wholeMs: sequenceShownAt[sequenceShownAt.length - 1] - t, frames: app.last!.motion.frames, parts: sequenceShownAt.length };
  },
  firstMotionMs: () => firstMotionAt,
  loseWebGpuDevice: async () => {
    const d = await app.model?.webgpuDevice?.();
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
if (window.__actformerTestHook) window.__actformer = hook;

// ---- Start --------------------------------------------------------------------------------------
async function start() {
  bindUi();
  syncPlaybar();
  const params = readParams(location.search);
  const backendParam = resolveBackend(params.backend);
  if (backendParam.value === 'auto' || backendParam.value === 'js') prestartJsWorker();
  // Start fetching the runtime (the build that will be used) while the catalogue loads.
  let runtimeStarted!: () => void;
  const runtimeFetching = new Promise<void>((r) => (runtimeStarted = r));
  void (async () => {
    // Automatic mode draws the first motion with the JavaScript runtime and loads onnxruntime only
    // after it (AppController.measure): its 11 MB download and compile were most of the wait. An
    // explicit ?backend=wasm|webgpu starts fetching that runtime at once.
    if (backendParam.value === 'auto' || backendParam.value === 'js') return;
    const t0 = performance.now();
    const gpu = backendParam.value === 'webgpu' && await probeWebGPU();
    if (backendParam.value === 'webgpu') log('webgpu-probe', `${gpu ? 'adapter found' : 'no adapter'} (${Math.round(performance.now() - t0)} ms)`);
    const warm = warmUp(gpu ? 'webgpu' : 'wasm');
    void warm.started.then(runtimeStarted);
    await warm.done;
    log('runtime', `onnxruntime ${gpu ? 'WebGPU' : 'WASM'} build initialised`);
  })().catch((e) => log('warmup', `runtime warm-up failed: ${errorText(e)}`)).finally(() => runtimeStarted());
  await loadCatalogue();
  log('catalogue', `${catalogue.ids.length} models`);
  if (catalogue.usable().length === 0) {
    showError(catalogue.ids.length ? 'No model could be loaded: every model’s metadata failed to load.' : 'No model is listed in models/manifest.json.');
    ui.retry.onclick = () => location.reload();
    return;
  }
  const initial = initialState(params, catalogue, randomSeed);
  Object.assign(state, initial.state);
  const notices = initial.notices;
  ui.backend.value = state.backend;
  ui.fp16.checked = state.fp16;
  ui.variations.value = String(state.variations);
  setSeed(state.seed, false);
  for (const n of notices) notify(n, 'warn');
  ui.seed.title = `A whole number 0 … ${UINT32_MAX}`;

  const loading = selectModel(state.model);
  // The WebGL set-up and the first frame's shader compile block the main thread for a while
  // (hundreds of ms with a software GL): run them while something else works — in automatic
  // mode the JavaScript runtime's worker computing the first motion (the model file was
  // preloaded from the page's head), else the onnxruntime download and compile.
  const first = loading.then((ok) => (ok ? generate() : undefined));
  const handedOver = state.backend === 'auto' || state.backend === 'js'
    ? loading.then(() => new Promise((r) => setTimeout(r, 0)))   // the run is posted to the worker by then
    : runtimeFetching;
  await Promise.race([handedOver, new Promise((r) => setTimeout(r, state.backend === 'auto' ? 400 : 1000))]);
  initRenderer();
  renderer?.setFollow(ui.follow.checked);
  if (app.last) showResult(app.last, null);   // the first motion came in before the view existed
  log('renderer', 'ready');
  void renderer?.prepare().catch(() => undefined).finally(() => {
    log('renderer', 'shaders compiled');
    startRenderLoop();
  });
  await first;
  startRenderLoop();
  hook.isReady = true;
}

hook.ready = start().catch((e) => {
  log('fatal', errorText(e));
  console.error(e);
});
