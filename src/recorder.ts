/**
 * Recording the 3D view as a video: MediaRecorder on a 2D canvas that receives a copy of every
 * frame right after it is drawn (a WebGL canvas's own capture stream delivers no frames in some
 * browsers, headless Chromium among them), WebM with VP9 when the browser has it, else VP8.
 */

/** The WebM flavour this browser records, or '' when MediaRecorder cannot record WebM. */
export function webmType(): string {
  const R = (globalThis as { MediaRecorder?: typeof MediaRecorder }).MediaRecorder;
  if (!R) return '';
  return ['video/webm;codecs=vp9', 'video/webm;codecs=vp8', 'video/webm'].find((t) => R.isTypeSupported(t)) ?? '';
}

export class CanvasRecorder {
  private copy = document.createElement('canvas');
  private ctx: CanvasRenderingContext2D;
  private recorder: MediaRecorder;
  private chunks: Blob[] = [];
  private stopped: Promise<void>;
  private t0 = performance.now();

  /** Start recording `source`; call copyFrame() after each frame is drawn, then stop(). */
  constructor(private source: HTMLCanvasElement, fps = 30) {
    const type = webmType();
    if (!type) throw new Error('this browser cannot record video (no MediaRecorder with WebM)');
    // even sizes: some encoders refuse odd frame dimensions
    this.copy.width = source.width & ~1;
    this.copy.height = source.height & ~1;
    this.ctx = this.copy.getContext('2d')!;
    this.copyFrame();
    this.recorder = new MediaRecorder(this.copy.captureStream(fps), { mimeType: type, videoBitsPerSecond: 4_000_000 });
    this.recorder.ondataavailable = (e) => { if (e.data.size) this.chunks.push(e.data); };
    this.stopped = new Promise<void>((resolve, reject) => {
      this.recorder.onstop = () => resolve();
      this.recorder.onerror = (e) => reject(new Error(`recording failed: ${(e as unknown as { error?: Error }).error?.message ?? 'unknown error'}`));
    });
    this.recorder.start(250);
  }

  /** Frames copied so far, and the longest wait between two of them (ms): a busy page draws few. */
  frames = 0;
  maxGapMs = 0;
  private lastCopy = performance.now();

  /** Copy the frame just drawn (call right after rendering, in the same task). */
  copyFrame(): void {
    this.ctx.drawImage(this.source, 0, 0, this.copy.width, this.copy.height);
    const now = performance.now();
    this.maxGapMs = Math.max(this.maxGapMs, now - this.lastCopy);
    this.lastCopy = now;
    this.frames++;
  }

  /** Milliseconds since recording started. */
  get elapsedMs(): number { return performance.now() - this.t0; }

  /** Stop and return the WebM and how long it recorded. */
  async stop(): Promise<{ blob: Blob; ms: number }> {
    this.recorder.stop();
    await this.stopped;
    for (const track of (this.recorder.stream as MediaStream).getTracks()) track.stop();
    return { blob: new Blob(this.chunks, { type: 'video/webm' }), ms: performance.now() - this.t0 };
  }
}
