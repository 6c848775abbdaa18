// The job's image on a canvas, over its tile grid: queued, rendering (and by whom), done, failed.
// One canvas whatever the tile count; state lives in typed arrays and is drawn once per frame.
// A progressive job's grid is that of the pass being rendered: it fills in again each pass.

import { frameScheduler } from "./util.js";

export const QUEUED = 0, RENDERING = 1, DONE = 2, FAILED = 3;

const STYLE = {
  veil: "rgba(10, 12, 17, 0.62)", // over queued tiles (the preview's checkerboard shows through)
  earlier: "rgba(10, 12, 17, 0.38)", // over a later pass's queued tiles: an earlier pass's pixels
  fresh: "rgba(62, 207, 142, 0.40)", // done since the last preview fetch: pixels on their way
  rendering: "rgba(76, 141, 255, 0.30)",
  renderingEdge: "#6ea2ff",
  failed: "rgba(255, 93, 93, 0.45)",
  grid: "rgba(255, 255, 255, 0.10)",
  empty: "#1b1f27",
  marked: "#f5b942",
};

export class TileCanvas {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.invalidate = frameScheduler(() => this.draw());
    this.onDraw = () => {};
    // The room it has, kept from the observer: reading it while drawing would force a layout.
    this.room = { width: canvas.parentElement.clientWidth, height: window.innerHeight };
    new ResizeObserver(([entry]) => {
      this.room = { width: entry.contentRect.width, height: window.innerHeight };
      this.invalidate();
    }).observe(canvas.parentElement);
    window.addEventListener("resize", () => { this.room.height = window.innerHeight; this.invalidate(); });
    this.reset(null);
  }

  /** A new job (or none): {width, height, tile_size}. */
  reset(job) {
    this.job = job;
    const n = job ? Math.ceil(job.width / job.tile_size) * Math.ceil(job.height / job.tile_size) : 0;
    this.cols = job ? Math.ceil(job.width / job.tile_size) : 0;
    this.state = new Uint8Array(n);
    this.fresh = new Uint8Array(n); // done, but not yet in the drawn preview
    this.workerOf = new Map(); // rendering tile → worker label
    this.done = 0;
    this.duplicates = 0; // tile events for tiles already done (a resumed stream sends none)
    this.fromSnapshot = new Uint8Array(n); // done per /tiles: its one event may still come
    this.preview = null;
    this.previewTiles = 0;
    this.final = false;
    this.finished = null; // the job's final status, once known
    this.marked = -1; // the tile the task view points at (an outline), or -1
    this.pass = 1; // the pass the grid is of (a progressive job's; 1 for a plain one)
    this.invalidate();
  }

  /** A progressive job's next pass begins: its tiles are queued again (showing the pass before's
   * pixels), none done until its events come or settle() names the tiles no pass refines. */
  newPass(pass) {
    this.pass = pass;
    this.state.fill(QUEUED);
    this.fresh.fill(0);
    this.fromSnapshot.fill(0);
    this.workerOf = new Map();
    this.done = 0;
    this.previewTiles = 0;
    this.final = false;
    this.invalidate();
  }

  /** The tiles done in this pass per /tiles: the settled ones, and any of the pass already in. */
  settle(done) {
    for (const t of done) if (this.state[t] !== DONE) this.markDone(t, true);
  }

  get size() { return this.state.length; }

  /** A tile is done: from its event, or (snapshot) from /jobs/{id}/tiles. */
  markDone(tile, snapshot = false) {
    if (tile < 0 || tile >= this.size) return;
    if (this.state[tile] === DONE) {
      if (!snapshot && this.fromSnapshot[tile]) this.fromSnapshot[tile] = 0; // its event, replayed
      else this.duplicates++;
      return;
    }
    if (snapshot) this.fromSnapshot[tile] = 1;
    this.state[tile] = DONE;
    this.fresh[tile] = 1;
    this.workerOf.delete(tile);
    this.done++;
    this.invalidate();
  }

  /** Outline one tile (the task view's tooltip is about it), or none (-1). */
  mark(tile) {
    if (tile === this.marked) return;
    this.marked = tile;
    this.invalidate();
  }

  allDone() {
    this.state.fill(DONE);
    this.done = this.size;
    this.invalidate();
  }

  /** The tiles being rendered now: Map tile → worker label (from GET /workers). */
  setRendering(map) {
    for (const t of this.workerOf.keys()) if (this.state[t] === RENDERING) this.state[t] = QUEUED;
    this.workerOf = new Map();
    for (const [t, who] of map) {
      if (t >= 0 && t < this.size && this.state[t] !== DONE) {
        this.state[t] = RENDERING;
        this.workerOf.set(t, who);
      }
    }
    this.invalidate();
  }

  /** The job ended. A failed job's error names the tile that failed it ("tile 12 (…)…"); the
   * tiles it left unrendered stay veiled, like a cancelled job's. */
  setFinished(status, error = "") {
    this.finished = status;
    for (const t of this.workerOf.keys()) if (this.state[t] === RENDERING) this.state[t] = QUEUED;
    this.workerOf = new Map();
    const culprit = status === "failed" && /\btile (\d+)\b/.exec(error || "");
    if (culprit && this.state[+culprit[1]] !== DONE) this.state[+culprit[1]] = FAILED;
    this.invalidate();
  }

  /** Which tiles a preview fetched now will hold at least. */
  snapshot() { return this.state.map((s) => (s === DONE ? 1 : 0)); }

  setPreview(bitmap, snapshot, final = false) {
    if (this.preview && this.preview.close) this.preview.close();
    this.preview = bitmap;
    this.final = final;
    let tiles = 0;
    for (let t = 0; t < this.size; t++) {
      if (snapshot[t] || final) { this.fresh[t] = 0; tiles++; }
    }
    this.previewTiles = final ? this.size : tiles;
    this.invalidate();
  }

  /** The canvas's backing size for the space it has (CSS px × devicePixelRatio). */
  fit() {
    const { canvas, job } = this;
    const aspect = job ? job.width / job.height : 4 / 3;
    const maxH = Math.max(160, this.room.height * 0.58);
    const cssW = Math.max(1, Math.min(this.room.width, maxH * aspect));
    const cssH = cssW / aspect;
    const dpr = window.devicePixelRatio || 1;
    const w = Math.round(cssW * dpr), h = Math.round(cssH * dpr);
    if (canvas.width !== w || canvas.height !== h) {
      canvas.width = w;
      canvas.height = h;
      canvas.style.width = `${cssW}px`;
      canvas.style.height = `${cssH}px`;
    }
    return dpr;
  }

  draw() {
    const { ctx, canvas, job } = this;
    const dpr = this.fit();
    const W = canvas.width, H = canvas.height;
    ctx.clearRect(0, 0, W, H);
    if (!job) return;
    const s = W / job.width;
    if (this.preview) {
      ctx.imageSmoothingEnabled = s < 1; // big pixels stay crisp when enlarged
      ctx.drawImage(this.preview, 0, 0, W, H);
    } else {
      ctx.fillStyle = STYLE.empty;
      ctx.fillRect(0, 0, W, H);
    }
    Object.assign(this.canvas.dataset, { // for people poking around, and for the tests
      tilesTotal: this.size, tilesDone: this.done, previewTiles: this.previewTiles, final: this.final ? "1" : "",
      duplicates: this.duplicates, scale: s, pass: this.pass,
    });
    this.onDraw();
    const ts = job.tile_size * s;
    const rect = (t) => {
      const x = (t % this.cols) * ts, y = Math.floor(t / this.cols) * ts;
      return [x, y, Math.min(ts, W - x), Math.min(ts, H - y)];
    };
    if (!this.final) this.drawStates(ts, rect, dpr);
    if (this.marked >= 0 && this.marked < this.size) {
      const [x, y, w, h] = rect(this.marked);
      ctx.strokeStyle = STYLE.marked;
      ctx.lineWidth = Math.max(1.5, 2 * dpr);
      ctx.strokeRect(x + 1, y + 1, w - 2, h - 2);
    }
  }

  /** The veils over queued, fresh, rendering and failed tiles, the grid, the workers' names. */
  drawStates(ts, rect, dpr) {
    const { ctx, canvas } = this;
    const W = canvas.width, H = canvas.height;
    const fill = (color, test) => {
      ctx.beginPath();
      for (let t = 0; t < this.size; t++) if (test(t)) ctx.rect(...rect(t));
      ctx.fillStyle = color;
      ctx.fill();
    };
    fill(this.pass > 1 ? STYLE.earlier : STYLE.veil, (t) => this.state[t] === QUEUED);
    fill(STYLE.fresh, (t) => this.state[t] === DONE && this.fresh[t]);
    fill(STYLE.rendering, (t) => this.state[t] === RENDERING);
    fill(STYLE.failed, (t) => this.state[t] === FAILED);

    if (ts >= 6) { // the grid, where it does not drown the image
      ctx.beginPath();
      for (let x = ts; x < W - 0.5; x += ts) { ctx.moveTo(Math.round(x) + 0.5, 0); ctx.lineTo(Math.round(x) + 0.5, H); }
      for (let y = ts; y < H - 0.5; y += ts) { ctx.moveTo(0, Math.round(y) + 0.5); ctx.lineTo(W, Math.round(y) + 0.5); }
      ctx.strokeStyle = STYLE.grid;
      ctx.lineWidth = 1;
      ctx.stroke();
    }
    // Tiles being rendered: an outline, and the worker's name where there is room for it.
    ctx.strokeStyle = STYLE.renderingEdge;
    ctx.lineWidth = Math.max(1.5, 2 * dpr);
    ctx.font = `${Math.round(11 * dpr)}px ui-monospace, monospace`;
    ctx.textBaseline = "middle";
    ctx.textAlign = "center";
    for (const [t, who] of this.workerOf) {
      const [x, y, w, h] = rect(t);
      ctx.strokeRect(x + 1, y + 1, w - 2, h - 2);
      if (w >= 34 * dpr && h >= 16 * dpr) {
        ctx.fillStyle = "#fff";
        ctx.fillText(String(who).slice(0, Math.floor(w / (7 * dpr))), x + w / 2, y + h / 2);
      }
    }
  }
}
