// Farm-wide throughput over the last minutes, drawn on a canvas (no chart library).
// Fed with the farm's running totals of committed tiles and rays (GET /throughput: the history
// the API samples every few seconds, then the totals at each poll), so a page opened now shows
// the last minutes at once; a point's rate is the change over the last few seconds, which
// smooths the polls' jitter. The canvas's data-points, data-from (the oldest point's time, ms)
// and data-peak (the highest tiles per second shown) say what it holds.

import { count, frameScheduler } from "./util.js";

const WINDOW_MS = 5 * 60_000;
const SMOOTH_MS = 4000;
export const HISTORY_S = (WINDOW_MS + SMOOTH_MS) / 1000; // what a page asks for when it opens

export class ThroughputChart {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.samples = []; // {t, tiles, rays}: running totals
    this.since = null; // the first sample: a page opened a minute ago shows that minute
    this.points = []; // {t, tiles, rays}: per-second rates
    this.invalidate = frameScheduler(() => this.draw());
    new ResizeObserver(() => this.invalidate()).observe(canvas.parentElement);
  }

  /** A GET /throughput answer: its samples and its totals now, those newer than we have. */
  feed(body) {
    for (const p of [...body.samples, body.now]) this.add(p.t * 1000, p.tiles_done, p.rays);
  }

  add(t, tiles, rays) {
    const s = this.samples;
    if (s.length && t <= s[s.length - 1].t) return; // known already (polls overlap the history)
    if (this.since == null) this.since = t;
    s.push({ t, tiles, rays });
    while (s.length > 2 && t - s[1].t > WINDOW_MS + SMOOTH_MS) s.shift();
    let j = s.length - 2;
    while (j > 0 && t - s[j].t < SMOOTH_MS) j--;
    if (j >= 0 && t > s[j].t) {
      const dt = (t - s[j].t) / 1000; // totals start again from 0 if Redis was emptied
      this.points.push({ t, tiles: Math.max(0, tiles - s[j].tiles) / dt,
                         rays: Math.max(0, rays - s[j].rays) / dt }); // prettier-ignore
    }
    while (this.points.length && t - this.points[0].t > WINDOW_MS) this.points.shift();
    const d = this.canvas.dataset, pts = this.points;
    d.points = pts.length;
    d.from = pts.length ? pts[0].t : "";
    d.peak = pts.reduce((m, p) => Math.max(m, p.tiles), 0);
    this.invalidate();
  }

  current() { return this.points[this.points.length - 1] || { tiles: 0, rays: 0 }; }

  draw() {
    const { canvas, ctx } = this;
    const dpr = window.devicePixelRatio || 1;
    const cssW = canvas.parentElement.clientWidth, cssH = 150;
    if (canvas.width !== Math.round(cssW * dpr)) {
      canvas.width = Math.round(cssW * dpr);
      canvas.height = Math.round(cssH * dpr);
      canvas.style.width = `${cssW}px`;
      canvas.style.height = `${cssH}px`;
    }
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, cssW, cssH);
    const left = 38, right = cssW - 8, top = 10, bottom = cssH - 20;
    const now = this.points.length ? this.points[this.points.length - 1].t : Date.now();
    const span = Math.min(WINDOW_MS, Math.max(60_000, now - (this.since ?? now)));
    const pts = this.points.filter((p) => now - p.t <= span);
    const max = niceCeil(Math.max(1, ...pts.map((p) => p.tiles)));
    const x = (t) => right - ((now - t) / span) * (right - left);
    const y = (v) => bottom - (v / max) * (bottom - top);

    ctx.font = "11px system-ui, sans-serif";
    ctx.fillStyle = "#8b93a7";
    ctx.strokeStyle = "rgba(255,255,255,0.07)";
    ctx.lineWidth = 1;
    ctx.textAlign = "right";
    ctx.textBaseline = "middle";
    for (const v of [0, max / 2, max]) {
      ctx.beginPath();
      ctx.moveTo(left, Math.round(y(v)) + 0.5);
      ctx.lineTo(right, Math.round(y(v)) + 0.5);
      ctx.stroke();
      ctx.fillText(v >= 1000 ? count(v, 2) : String(+v.toPrecision(3)), left - 6, y(v));
    }
    ctx.textBaseline = "top";
    const agoLabel = (d) => (d === 0 ? "now" : d < 120_000 ? `${Math.round(d / 1000)} s ago`
      : `${+(d / 60_000).toFixed(1)} min ago`);
    for (const [d, align] of [[span, "left"], [span / 2, "center"], [0, "right"]]) {
      ctx.textAlign = align;
      ctx.fillText(agoLabel(d), x(now - d), bottom + 5);
    }
    if (pts.length < 2) return;
    ctx.beginPath();
    pts.forEach((p, i) => (i ? ctx.lineTo(x(p.t), y(p.tiles)) : ctx.moveTo(x(p.t), y(p.tiles))));
    ctx.strokeStyle = "#4c8dff";
    ctx.lineWidth = 2;
    ctx.lineJoin = "round";
    ctx.stroke();
    ctx.lineTo(x(pts[pts.length - 1].t), bottom);
    ctx.lineTo(x(pts[0].t), bottom);
    ctx.closePath();
    const gradient = ctx.createLinearGradient(0, top, 0, bottom);
    gradient.addColorStop(0, "rgba(76,141,255,0.35)");
    gradient.addColorStop(1, "rgba(76,141,255,0.02)");
    ctx.fillStyle = gradient;
    ctx.fill();
  }
}

/** 1, 2, 5 × 10^k at or above v */
function niceCeil(v) {
  const p = 10 ** Math.floor(Math.log10(v));
  return [1, 2, 5, 10].map((m) => m * p).find((c) => c >= v);
}
