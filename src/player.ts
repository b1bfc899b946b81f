/** Playback clock: fractional frame position, speed, loop, play/pause, stepping. Framework-free. */
export class Player {
  frames = 1;
  fps = 30;
  speed = 1;
  loop = true;
  playing = true;
  /** Fractional frame position in [0, frames - 1]. */
  position = 0;

  setClip(frames: number, fps: number, keepPosition = false): void {
    this.frames = Math.max(1, frames);
    this.fps = fps > 0 ? fps : 30;
    this.position = keepPosition ? Math.min(this.position, this.frames - 1) : 0;
  }

  /** Advance by dt seconds; returns the new position. */
  tick(dt: number): number {
    if (!this.playing || this.frames <= 1) return this.position;
    const last = this.frames - 1;
    // Looping plays frames 0..T-1 then wraps (the wrap interval is one frame long).
    let p = this.position + Math.min(dt, 0.25) * this.fps * this.speed;
    if (this.loop) {
      p %= this.frames;
      if (p < 0) p += this.frames;
    } else if (p >= last) {
      p = last;
      this.playing = false;
    } else if (p < 0) {
      p = 0;
      this.playing = false;
    }
    this.position = p;
    return p;
  }

  /** Integer frame shown to people (0-based). */
  get frame(): number {
    return Math.min(this.frames - 1, Math.floor(this.position + 1e-6));
  }

  seek(frame: number): void {
    this.position = Math.max(0, Math.min(this.frames - 1, frame));
  }

  step(delta: number): void {
    this.playing = false;
    const f = this.frame + delta;
    this.position = this.loop ? ((f % this.frames) + this.frames) % this.frames : Math.max(0, Math.min(this.frames - 1, f));
  }

  toggle(): boolean {
    if (!this.playing && !this.loop && this.frame >= this.frames - 1) this.position = 0;
    this.playing = !this.playing;
    return this.playing;
  }
}
