// The task view: each tile's task record (GET /jobs/{id}/tiles?detail=true) as a tooltip over the
// tile grid (hover; a click pins it), a sortable table of the slowest tiles and the failed ones,
// and the workers kept off the job (its blocklist: block_after of its tiles raised on each).
// The records are fetched when the view opens and again when tiles finish or the status changes,
// at most once a second (and no more often than three times what a fetch takes: a job of
// thousands of tiles does not fetch per tile).

import { api } from "./api.js";
import { DONE, FAILED, RENDERING } from "./tiles.js";
import { $, duration, el, setText } from "./util.js";

const MIN_GAP_MS = 1000;
const SLOWEST = 20; // the table's slowest tiles; failed ones are all listed
const STATE_ORDER = { failed: 0, rendering: 1, queued: 2, done: 3 };
const COLUMNS = [ // key, header, numeric
  ["tile", "Tile", true], ["state", "State", false], ["worker", "Worker", false],
  ["attempts", "Attempts", true], ["seconds", "Seconds", true], ["error", "Last error", false],
];

export class TaskView {
  constructor(root, tiles) {
    this.root = root;
    this.tiles = tiles; // the TileCanvas: its job, grid and live states
    this.canvas = tiles.canvas;
    this.figure = this.canvas.closest(".jv-figure");
    this.tip = $("#jv-tip", root);
    this.tbody = $("#jv-tasks", root);
    this.blockedLine = el("p", { id: "jv-blocked", class: "blocked small", hidden: true,
      title: "These workers take none of this job's tiles; a retry of the job clears the list." });
    $("#jv-tasks-summary", root).closest("header").after(this.blockedLine);
    this.sort = { key: "seconds", dir: -1 };
    this.gen = 0;
    const head = $("#jv-tasks-head", root);
    head.replaceChildren(...COLUMNS.map(([key, label, num]) => el("th",
      { class: num ? "num" : null, dataset: { key } },
      el("button", { type: "button", class: "sort", title: `Sort by ${label.toLowerCase()}` }, label))));
    head.addEventListener("click", (ev) => {
      const th = ev.target.closest("th[data-key]");
      if (!th) return;
      const key = th.dataset.key;
      this.sort = { key, dir: this.sort.key === key ? -this.sort.dir : key === "seconds" ? -1 : 1 };
      this.drawTable();
    });
    this.tbody.addEventListener("click", (ev) => {
      const tr = ev.target.closest("tr[data-tile]");
      if (tr) this.pin(+tr.dataset.tile, null);
    });
    this.canvas.addEventListener("mousemove", (ev) => {
      if (this.pinned != null) return;
      const t = this.tileAt(ev);
      if (t == null) this.hideTip(); else this.showTip(t, ev);
    });
    this.canvas.addEventListener("mouseleave", () => { if (this.pinned == null) this.hideTip(); });
    this.canvas.addEventListener("click", (ev) => {
      const t = this.tileAt(ev);
      if (t == null || t === this.pinned) this.unpin(); else this.pin(t, ev);
    });
    this.reset(null);
  }

  reset(job) {
    clearTimeout(this.timer);
    this.gen++;
    Object.assign(this, {
      job, records: [], byTile: new Map(), pinned: null, hovered: null, timer: 0, busy: false,
      again: false, lastAt: 0, gap: MIN_GAP_MS, fetched: false, blocked: [], blockAfter: 0,
    });
    this.tiles.mark(-1);
    this.hideTip();
    this.drawTable();
    this.drawBlocked();
    if (job) this.changed(true);
  }

  /** Tiles finished or the status changed: fetch the records again (throttled). */
  changed(soon = false) {
    if (!this.job) return;
    if (this.busy) { this.again = true; return; }
    if (this.timer && !soon) return;
    clearTimeout(this.timer);
    const wait = Math.max(0, this.lastAt + this.gap - performance.now());
    this.timer = setTimeout(() => this.fetch(), wait);
  }

  async fetch() {
    const gen = this.gen, job = this.job;
    this.timer = 0;
    if (!job) return;
    this.busy = true;
    const t0 = performance.now();
    try {
      const body = await api(`/jobs/${job.id}/tiles?detail=true`);
      if (this.gen !== gen) return;
      this.records = body.tiles;
      this.byTile = new Map(body.tiles.map((r) => [r.tile, r]));
      this.fetched = true;
      this.blocked = body.blocked_workers || [];
      this.blockAfter = body.block_after;
      this.drawTable();
      this.drawTip();
      this.drawBlocked();
    } catch (e) {
      if (this.gen !== gen) return; // else: the next change tries again
    } finally {
      if (this.gen === gen) {
        this.busy = false;
        this.lastAt = performance.now();
        this.gap = Math.max(MIN_GAP_MS, 3 * (this.lastAt - t0));
        if (this.again) { this.again = false; this.changed(); }
      }
    }
  }

  /** The tile under the mouse, or null. */
  tileAt(ev) {
    const job = this.job;
    if (!job) return null;
    const r = this.canvas.getBoundingClientRect();
    const x = ((ev.clientX - r.left) / r.width) * job.width;
    const y = ((ev.clientY - r.top) / r.height) * job.height;
    if (!(x >= 0 && y >= 0 && x < job.width && y < job.height)) return null;
    const t = Math.floor(y / job.tile_size) * this.tiles.cols + Math.floor(x / job.tile_size);
    return t < this.tiles.size ? t : null;
  }

  /** What is known of tile t: its record, overtaken by what the canvas knows since. */
  record(t) {
    const rec = { tile: t, state: "queued", worker: null, attempts: 0, seconds: null, error: null,
                  ...(this.byTile.get(t) || {}) }; // prettier-ignore
    const live = this.tiles.state[t];
    if (live === DONE && rec.state !== "done") {
      rec.state = "done";
      this.changed(); // its worker and seconds are on their way
    } else if (live === RENDERING && rec.state === "queued") {
      Object.assign(rec, { state: "rendering", worker: this.tiles.workerOf.get(t) ?? rec.worker });
    } else if (live === FAILED) rec.state = "failed";
    return rec;
  }

  pin(t, ev) {
    this.pinned = t;
    this.showTip(t, ev);
  }

  unpin() {
    this.pinned = null;
    this.hideTip();
  }

  showTip(t, ev) {
    this.hovered = t;
    this.tiles.mark(t);
    const fig = this.figure.getBoundingClientRect();
    let x, y;
    if (ev) { x = ev.clientX - fig.left + 14; y = ev.clientY - fig.top + 14; } else { // by the tile
      const c = this.canvas.getBoundingClientRect(), s = c.width / this.job.width;
      const ts = this.job.tile_size * s;
      x = c.left - fig.left + ((t % this.tiles.cols) + 1) * ts + 6;
      y = c.top - fig.top + Math.floor(t / this.tiles.cols) * ts;
    }
    this.tip.hidden = false;
    this.drawTip();
    const w = this.tip.offsetWidth;
    this.tip.style.left = `${Math.max(0, Math.min(x, fig.width - w))}px`;
    this.tip.style.top = `${Math.max(0, y)}px`;
  }

  hideTip() {
    this.hovered = null;
    this.tip.hidden = true;
    this.tiles.mark(-1);
  }

  drawTip() {
    const t = this.pinned ?? this.hovered;
    if (t == null || this.tip.hidden) return;
    const r = this.record(t);
    this.tip.dataset.tile = t;
    this.tip.dataset.state = r.state;
    this.tip.classList.toggle("pinned", this.pinned != null);
    const row = (label, value, cls) => el("div", { class: cls }, el("dt", {}, label), el("dd", {}, value));
    const rect = r.rect ? `${r.rect[2] - r.rect[0]}×${r.rect[3] - r.rect[1]} px at ${r.rect[0]},${r.rect[1]}` : "";
    this.tip.replaceChildren(
      el("div", { class: "tip-head" }, el("strong", {}, `Tile ${t}`), " ",
        el("span", { class: `badge ${r.state}` }, r.state)),
      el("dl", {},
        row("Worker", r.worker || "—", "tip-worker"),
        row("Attempts", String(r.attempts ?? 0), "tip-attempts"),
        row("Render", r.seconds == null ? "—" : `${r.seconds.toFixed(3)} s`, "tip-seconds"),
        rect ? row("Pixels", rect) : null,
        r.error ? row("Last error", r.error, "tip-error") : null),
      el("div", { class: "muted small" }, this.pinned != null ? "pinned · click the tile again to unpin"
        : this.fetched ? "click to pin" : "loading the task records…"));
  }

  /** "kept off this job: w1, w2 (3 of its tiles failed on each)", or nothing. */
  drawBlocked() {
    const line = this.blockedLine, ws = this.blocked;
    line.hidden = !ws.length;
    const names = ws.flatMap((w, i) => [i ? ", " : null,
      el("span", { class: "mono", dataset: { worker: w } }, w)]);
    const failed = `${this.blockAfter} of its tiles failed on ${ws.length > 1 ? "each" : "it"}`;
    line.replaceChildren("kept off this job: ", ...names.filter((n) => n != null), ` (${failed})`);
  }

  /** The slowest done tiles and every failed one, sorted by the chosen column. */
  rows() {
    const done = this.records.filter((r) => r.state === "done" && r.seconds != null);
    done.sort((a, b) => b.seconds - a.seconds);
    const failed = this.records.filter((r) => r.state === "failed" || (r.error && r.state !== "done"));
    const { key, dir } = this.sort;
    const value = (r) => (key === "state" ? STATE_ORDER[r.state] : r[key]);
    const rows = [...failed, ...done.slice(0, SLOWEST)];
    rows.sort((a, b) => {
      const va = value(a), vb = value(b);
      if (va == null || vb == null) return va == null ? (vb == null ? a.tile - b.tile : 1) : -1;
      const c = typeof va === "string" ? va.localeCompare(vb) : va - vb;
      return c ? c * dir : a.tile - b.tile;
    });
    return { rows, done: done.length, failed: failed.length };
  }

  drawTable() {
    const { rows, done, failed } = this.rows();
    for (const th of this.root.querySelectorAll("#jv-tasks-head th")) {
      const on = th.dataset.key === this.sort.key;
      if (on) th.setAttribute("aria-sort", this.sort.dir > 0 ? "ascending" : "descending");
      else th.removeAttribute("aria-sort");
    }
    this.tbody.replaceChildren(...rows.map((r) => el("tr",
      { dataset: { tile: r.tile, state: r.state }, title: "Show this tile on the grid" },
      el("td", { class: "num" }, String(r.tile)),
      el("td", {}, el("span", { class: `badge ${r.state}` }, r.state)),
      el("td", { class: "mono small" }, r.worker || "—"),
      el("td", { class: "num" }, String(r.attempts ?? 0)),
      el("td", { class: "num" }, r.seconds == null ? "—" : r.seconds < 10 ? `${r.seconds.toFixed(3)} s` : duration(r.seconds)),
      el("td", { class: "task-error" }, r.error || ""))));
    if (!rows.length) {
      this.tbody.append(el("tr", { class: "empty-row" }, el("td", { colspan: COLUMNS.length },
        this.fetched ? "No tile finished or failed yet." : "Loading…")));
    }
    const summary = $("#jv-tasks-summary", this.root);
    setText(summary, this.job ? `slowest ${Math.min(SLOWEST, done)} of ${done} done · ${failed} failed` : "");
  }
}
