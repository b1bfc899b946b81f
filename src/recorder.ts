/**
 * Recording the 3D view as a video: MediaRecorder on a 2D canvas that receives a copy of every
 * frame right after it is drawn (a WebGL canvas's own capture stream delivers no frames in some
 * browsers, headless Chromium among them), WebM with VP9 when the browser has it, else VP8.
 * The stream is fed by hand (captureStream(0) + requestFrame after each copy): with a timed
 * capture a busy page's few drawn frames were sometimes never sampled, leaving an empty file.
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
  private track: CanvasCaptureMediaStreamTrack | null = null;

  /** Start recording `source`; call copyFrame() after each frame is drawn, then stop(). */
  constructor(private source: HTMLCanvasElement) {
    const type = webmType();
    if (!type) throw new Error('this browser cannot record video (no MediaRecorder with WebM)');
    // even sizes: some encoders refuse odd frame dimensions
    this.copy.width = source.width & ~1;
    this.copy.height = source.height & ~1;
    this.ctx = this.copy.getContext('2d')!;
    const stream = this.copy.captureStream(0);
    this.track = (stream.getVideoTracks()[0] as CanvasCaptureMediaStreamTrack | undefined) ?? null;
    this.recorder = new MediaRecorder(stream, { mimeType: type, videoBitsPerSecond: 4_000_000 });
    this.recorder.ondataavailable = (e) => { if (e.data.size) this.chunks.push(e.data); };
    this.stopped = new Promise<void>((resolve, reject) => {
      this.recorder.onstop = () => resolve();
      this.recorder.onerror = (e) => reject(new Error(`recording failed: ${(e as unknown as { error?: Error }).error?.message ?? 'unknown error'}`));
    });
    this.recorder.start(250);
    this.copyFrame();
  }

  /** Frames copied so far, and the longest wait between two of them (ms): a busy page draws few. */
  frames = 0;
  maxGapMs = 0;
  private lastCopy = performance.now();

  /** Copy the frame just drawn (call right after rendering, in the same task). */
  copyFrame(): void {
    this.ctx.drawImage(this.source, 0, 0, this.copy.width, this.copy.height);
    this.track?.requestFrame();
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

/** Can this browser encode video frame by frame (WebCodecs)? Then recordings do not depend on how fast the page draws. */
export function canEncodeFrames(): boolean {
  return typeof globalThis.VideoEncoder === 'function' && typeof globalThis.VideoFrame === 'function';
}

export interface FrameEncodeOptions {
  /** The picture's size (rounded down to even numbers: some encoders refuse odd ones). */
  width: number;
  height: number;
  /** Frames per second of the video (the clip's fps times the playback speed). */
  fps: number;
  frames: number;
  /** Draw frame i and return the canvas it is on (read in the same task). */
  draw: (i: number) => CanvasImageSource;
  onProgress?: (done: number, total: number) => void;
}

/**
 * Encode a clip frame by frame into WebM (VP8, else VP9) with exact timestamps: every frame of the
 * clip is in the file and the duration is frames / fps however slowly the page draws. (A real-time
 * MediaRecorder capture on a busy machine got 1-5 frames for a 2 s clip, or none.)
 */
export async function encodeWebM(o: FrameEncodeOptions): Promise<{ blob: Blob; codec: string }> {
  const { Muxer, ArrayBufferTarget } = await import('webm-muxer');
  const width = o.width & ~1, height = o.height & ~1;
  const choices = [['vp8', 'V_VP8'], ['vp09.00.10.08', 'V_VP9']] as const;
  let chosen: (typeof choices)[number] | undefined;
  for (const c of choices) {
    const support = await VideoEncoder.isConfigSupported({ codec: c[0], width, height, bitrate: 4_000_000, framerate: o.fps, latencyMode: 'realtime' });
    if (support.supported) { chosen = c; break; }
  }
  if (!chosen) throw new Error('this browser cannot encode VP8 or VP9 video');
  const [codec, muxCodec] = chosen;
  const target = new ArrayBufferTarget();
  const muxer = new Muxer({ target, video: { codec: muxCodec, width, height, frameRate: o.fps }, firstTimestampBehavior: 'strict' });
  let failure: Error | null = null;
  const encoder = new VideoEncoder({
    output: (chunk, meta) => muxer.addVideoChunk(chunk, meta),
    error: (e) => { failure = e instanceof Error ? e : new Error(String(e)); },
  });
  encoder.configure({ codec, width, height, bitrate: 4_000_000, framerate: o.fps, latencyMode: 'realtime' });
  const copy = document.createElement('canvas');
  copy.width = width;
  copy.height = height;
  // a CPU-side canvas and frames from its pixels: a GPU-backed copy made every frame a slow readback
  const ctx = copy.getContext('2d', { willReadFrequently: true })!;
  const frameUs = 1e6 / o.fps;
  try {
    for (let i = 0; i < o.frames; i++) {
      if (failure) throw failure;
      ctx.drawImage(o.draw(i), 0, 0, width, height);  // same task as the draw: the buffer is still there
      const pixels = ctx.getImageData(0, 0, width, height).data;
      const frame = new VideoFrame(pixels, { format: 'RGBA', codedWidth: width, codedHeight: height, timestamp: Math.round(i * frameUs), duration: Math.round(frameUs) });
      encoder.encode(frame, { keyFrame: i % 60 === 0 });
      frame.close();
      // a bounded queue (each waiting frame holds a copy of the picture), and let the page breathe
      while (encoder.encodeQueueSize > 16 && !failure) await new Promise((ok) => setTimeout(ok, 10));
      if (i % 8 === 7) {
        o.onProgress?.(i + 1, o.frames);
        await new Promise((ok) => setTimeout(ok, 0));
      }
    }
    await encoder.flush();
    if (failure) throw failure;
  } finally {
    if (encoder.state !== 'closed') encoder.close();
  }
  muxer.finalize();
  return { blob: new Blob([target.buffer], { type: 'video/webm' }), codec: muxCodec };
}
