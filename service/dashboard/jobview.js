// One job, live: its image filling in tile by tile (tile events + preview.png), its numbers,
// its controls (controls.js), its tiles' task records (tasks.js) and downloads. A progressive
// job's grid fills in again each pass (`pass` events), and passes.js shows its pass and map.

import { API, ApiError, Stream, api, eventTime, serverNow } from "./api.js";
import { JobControls } from "./controls.js";
import { PassView } from "./passes.js";
import { TaskView } from "./tasks.js";
import { TileCanvas } from "./tiles.js";
import {
  $, count, duration, etaText, frameScheduler, isLive, jobLabel, localTime, ms, percent, rate,
  setText,
} from "./util.js";

const RATE_WINDOW_MS = 10_000;
const JOB_REFRESH_MS = 1000; // GET /jobs/{id} at most this often while tiles arrive
const SETTLE_MS = 100, SETTLE_TRIES = 100; // /tiles until a new pass has begun (the assembler's)

export class JobView {
  constructor(root, { onStreamState, onChange, onDeleted }) {
    this.root = root;
    this.onStreamState = onStreamState;
    this.onChange = onChange; // the job's record changed (the list may want it)
    this.tiles = new TileCanvas($("#jv-canvas", root));
    this.render = frameScheduler(() => this.draw());
    this.job = null;
    this.stream = null;
    this.controls = new JobControls(root, this, { onDeleted });
    this.tasks = new TaskView(root, this.tiles);
    this.passes = new PassView(root, this, $("#jv-canvas", root));
    this.clear();
  }

  get id() { return this.job ? this.job.id : this.pendingId; }

  clear() {
    if (this.stream) this.stream.close();
    clearTimeout(this.previewTimer);
    clearTimeout(this.refreshTimer);
    this.gen = (this.gen || 0) + 1; // async answers for an older view are dropped
    Object.assign(this, {
      job: null, pendingId: null, stream: null, tileTimes: [], raySamples: [], fetchedAt: 0,
      previewBusy: false, previewAgain: false, previewGap: 700, lastPreviewAt: 0,
      refreshTimer: 0, previewTimer: 0, lastRefreshAt: 0, message: "", rendering: [],
    });
    this.tiles.reset(null);
    this.controls.reset();
    this.tasks.reset(null);
    this.passes.reset();
  }

  /** The same job from the top (after a retry: a new run with its own stream). */
  reopen() {
    const id = this.id;
    this.clear();
    if (id) this.open(id);
  }

  async open(id) {
    if (this.id === id) return;
    this.clear();
    const gen = this.gen;
    this.pendingId = id;
    this.root.hidden = false;
    this.root.dataset.job = id;
    this.root.dataset.status = "";
    setText($("#jv-title", this.root), `job ${id}`);
    let job;
    try {
      job = await api(`/jobs/${id}`);
    } catch (e) {
      if (this.gen === gen) this.showMissing(id, e);
      return;
    }
    if (this.gen !== gen) return; // another job was picked meanwhile
    this.job = job;
    this.fetchedAt = serverNow();
    this.tiles.reset(job);
    this.tiles.pass = passShown(job);
    this.tasks.reset(job);
    // The tiles done so far come from /tiles (the events stream keeps only the last ~10,000
    // events); the stream then replays from ~10 s before its newest event (for the rates) and
    // goes on live. A dropped connection resumes after the last event seen.
    if (job.status === "done") {
      this.tiles.allDone(); // nothing more to stream: the final image says it all
    } else {
      let after = "";
      try {
        const snap = await api(`/jobs/${id}/tiles`);
        if (this.gen !== gen) return;
        for (const t of snap.done) this.tiles.markDone(t, true);
        after = snap.replay_from;
        if (betweenPasses(job) && snap.done.length >= snap.tiles_total) this.startPass(job.pass + 1);
      } catch (e) {
        if (this.gen !== gen) return; // else: the full replay from the first event will do
      }
      const stillThere = () => api(`/jobs/${id}`).then(() => true, (e) => e.status !== 404);
      this.stream = new Stream(`/jobs/${id}/events`, {
        tile: (d, eid) => this.onTile(d, eid),
        pass: (d) => this.onPass(d),
        status: (d) => this.onStatus(d, true),
      }, (state) => this.streamState(state), stillThere, after);
    }
    if (!isLive(job.status)) this.tiles.setFinished(job.status, job.error);
    this.schedulePreview(true);
    this.render();
  }

  streamState(state) {
    if (state === "gone") {
      this.message = "This job has been deleted.";
      this.render();
    }
    this.onStreamState(state === "gone" ? "live" : state);
  }

  showMissing(id, e) {
    this.root.dataset.status = "missing";
    this.message = e instanceof ApiError && e.status === 404
      ? `Job ${id} does not exist (it may have been deleted).`
      : `Cannot load job ${id}: ${e.message}`;
    this.render();
  }

  onTile(d, eventId) {
    if (!this.job) return;
    this.tileTimes.push(eventTime(eventId));
    if ((d.pass || 1) === this.tiles.pass) { // else a replayed tile of a pass before the grid's
      this.tiles.markDone(d.tile);
      if (d.tiles_done > this.job.tiles_done) {
        this.job.tiles_done = d.tiles_done;
        // a progressive job's progress is over all its passes: the API's (refresh)
        if (!this.job.progressive) this.job.progress = d.tiles_done / this.job.tiles_total;
      }
    }
    this.schedulePreview();
    this.refreshSoon();
    this.tasks.changed();
    this.passes.changed();
    this.render();
  }

  /** A progressive job's pass is over: unless it was the last (or the job is finishing) the
   * next one begins, and the grid fills in again. */
  onPass(d) {
    const job = this.job;
    if (!job || !job.progressive || d.pass < this.tiles.pass) return; // replayed: the grid is past it
    job.pass = Math.max(job.pass, d.pass);
    job.passes = d.passes;
    if (d.pass < d.passes && !job.finishing && isLive(job.status)) this.startPass(d.pass + 1);
    this.schedulePreview();
    this.refreshSoon(true);
    this.passes.changed();
    this.onChange(job);
    this.render();
  }

  /** The grid of a new pass: none of its tiles done but those /tiles names once it has begun. */
  startPass(pass) {
    this.tiles.newPass(pass);
    this.job.tiles_done = 0;
    this.settle(pass);
  }

  /** The tiles already settled (no pass refines them) count as done: /tiles lists them once the
   * assembler has begun the pass (until then it lists every tile of the pass before). */
  async settle(pass, tries = 0) {
    const id = this.job.id, gen = this.gen;
    let snap = null;
    try { snap = await api(`/jobs/${id}/tiles`); } catch (e) { /* again, below */ }
    if (this.gen !== gen || this.tiles.pass !== pass || !isLive(this.job.status)) return;
    if (!snap || snap.done.length >= snap.tiles_total) {
      if (tries < SETTLE_TRIES) setTimeout(() => this.settle(pass, tries + 1), SETTLE_MS);
      return;
    }
    this.tiles.settle(snap.done);
    this.job.tiles_done = Math.max(this.job.tiles_done, this.tiles.done);
    this.schedulePreview();
    this.render();
  }

  /** The API's record, with what the stream has said since kept (the record may be from before
   * the last events): a progressive job's passes finished and, while live, its tiles done in
   * the grid's pass (the record's may be of the pass before). */
  merged(record) {
    const job = { ...record, tiles_done: Math.max(record.tiles_done, this.tiles.done) };
    if (!record.progressive || !this.job) return job;
    job.pass = Math.max(record.pass, this.job.pass);
    if (isLive(record.status) && record.pass < this.tiles.pass) {
      job.tiles_done = Math.max(this.job.tiles_done, this.tiles.done);
    }
    return job;
  }

  /** A status change: from the stream, a refresh, or an action's answer (`record`, the job's). */
  onStatus(d, fromStream = false, record = null) {
    if (!this.job) return;
    if (record) {
      this.job = this.merged(record);
      this.onChange(this.job);
    }
    this.job.status = d.status;
    if (d.error) this.job.error = d.error;
    if (!isLive(d.status)) {
      // The server ends the stream after the final status: do not let EventSource reconnect.
      if (fromStream && this.stream) this.stream.close();
      if (this.tiles.finished !== d.status) {
        if (d.status === "done" && this.job.progressive) this.tiles.allDone(); // its last pass's
        this.tiles.setFinished(d.status, this.job.error);
        this.schedulePreview(true);
      }
    }
    if (fromStream) this.refreshSoon(true);
    this.tasks.changed(true);
    this.passes.changed();
    this.render();
  }

  /** GET /jobs/{id} soon (at most once a second): stats, ETA and times. */
  refreshSoon(now = false) {
    if (this.refreshTimer) {
      if (!now) return;
      clearTimeout(this.refreshTimer);
    }
    const wait = now ? 0 : Math.max(0, this.lastRefreshAt + JOB_REFRESH_MS - performance.now());
    this.refreshTimer = setTimeout(() => this.refresh(), wait);
  }

  async refresh() {
    const id = this.job && this.job.id, gen = this.gen;
    this.refreshTimer = 0;
    this.lastRefreshAt = performance.now();
    if (!id) return;
    let job;
    try { job = await api(`/jobs/${id}`); } catch (e) { return; }
    if (this.gen !== gen) return;
    if (isLive(job.status) && !isLive(this.job.status)) { // an answer from before the end
      Object.assign(job, { status: this.job.status, error: this.job.error });
      this.refreshSoon();
    }
    this.job = this.merged(job);
    this.fetchedAt = serverNow();
    this.raySamples.push({ t: this.fetchedAt, rays: job.stats.rays });
    while (this.raySamples.length > 2 && this.fetchedAt - this.raySamples[1].t > RATE_WINDOW_MS) {
      this.raySamples.shift();
    }
    if (!isLive(job.status) && this.tiles.finished !== job.status) {
      this.onStatus({ status: job.status, error: job.error });
    }
    this.onChange(this.job);
    this.render();
  }

  /** preview.png now and then: as often as it takes to make (≥ 0.7 s apart), then once final. */
  schedulePreview(soon = false) {
    if (!this.job) return;
    if (this.previewBusy) { this.previewAgain = true; return; }
    if (this.previewTimer && !soon) return;
    clearTimeout(this.previewTimer);
    const wait = soon ? 0 : Math.max(0, this.lastPreviewAt + this.previewGap - performance.now());
    this.previewTimer = setTimeout(() => this.fetchPreview(), wait);
  }

  async fetchPreview() {
    const job = this.job, gen = this.gen;
    this.previewTimer = 0;
    if (!job) return;
    this.previewBusy = true;
    const final = job.status === "done";
    const snapshot = this.tiles.snapshot();
    const t0 = performance.now();
    try {
      const r = await fetch(`${API}/jobs/${job.id}/preview.png`, { cache: "no-store" });
      if (r.ok) {
        const bitmap = await createImageBitmap(await r.blob());
        if (this.gen === gen) this.tiles.setPreview(bitmap, snapshot, final);
      }
    } catch (e) { /* the API is away: try again after the gap */ }
    if (this.gen !== gen) return;
    this.lastPreviewAt = performance.now();
    this.previewGap = Math.min(5000, Math.max(700, 3 * (this.lastPreviewAt - t0)));
    this.previewBusy = false;
    const behind = this.tiles.previewTiles < this.tiles.done;
    if (this.previewAgain || behind || (this.job.status === "done" && !final)) {
      this.previewAgain = false;
      this.schedulePreview(this.job.status === "done" && !final);
    }
  }

  /** From GET /workers: who renders which of this job's tiles. */
  setWorkers(workers) {
    if (!this.job) return;
    const mine = workers.filter((w) => w.alive && w.current && w.current.job === this.job.id);
    this.tiles.setRendering(new Map(mine.map((w) => [w.current.tile, w.pid ?? w.id])));
    this.rendering = mine;
    this.render();
  }

  /** Tiles per second over the last 10 s while live, on average once finished. */
  tileRate(now) {
    const job = this.job, started = ms(job.started_at);
    if (!started) return null;
    if (!isLive(job.status)) {
      const secs = (ms(job.finished_at) - started) / 1000;
      return secs > 0 ? job.tiles_done / secs : null;
    }
    const times = this.tileTimes;
    while (times.length && times[0] < now - RATE_WINDOW_MS) times.shift();
    const span = Math.min(RATE_WINDOW_MS, now - started) / 1000;
    return span > 0.5 ? times.length / span : null;
  }

  rayRate(now) {
    const job = this.job, started = ms(job.started_at);
    if (!started) return null;
    const end = isLive(job.status) ? now : ms(job.finished_at);
    const samples = this.raySamples;
    if (isLive(job.status) && samples.length >= 2) {
      const a = samples[0], b = samples[samples.length - 1];
      if (b.t - a.t >= 2000) return (b.rays - a.rays) / ((b.t - a.t) / 1000);
    }
    return end > started ? job.stats.rays / ((end - started) / 1000) : null;
  }

  /** Seconds left: the API's estimate (its cost model, a progressive job's later passes too:
   * the job list's and `rayfarm submit --wait`'s), counted down since it came. */
  eta(now) {
    const job = this.job;
    return job.eta_s == null ? null : Math.max(0, job.eta_s - (now - this.fetchedAt) / 1000);
  }

  /** Called once a second: clocks move on. */
  tick() { if (this.job && isLive(this.job.status)) this.render(); }

  draw() {
    const root = this.root, job = this.job;
    setText($("#jv-message", root), this.message);
    $("#jv-message", root).hidden = !this.message;
    this.controls.draw();
    this.passes.draw();
    if (!job) return;
    const now = serverNow();
    const live = isLive(job.status);
    root.dataset.status = job.status;
    setText($("#jv-title", root), jobLabel(job));
    setText($("#jv-id", root), `${job.id} · ${job.width} × ${job.height} px · ${job.tiles_total} tiles of ${job.tile_size} px · priority ${job.priority}`);
    const badge = $("#jv-status", root);
    setText(badge, job.status);
    badge.className = `badge ${job.status}`;
    setText($("#jv-progress", root), percent(job.progress));
    $("#jv-bar", root).style.width = `${(job.progress || 0) * 100}%`;
    setText($("#jv-tiles", root), `${job.tiles_done} / ${job.tiles_total}`);
    const paused = job.status === "paused";
    setText($("#jv-eta", root), paused ? "paused" : live ? etaText(this.eta(now)) : "—");
    const started = ms(job.started_at), finished = ms(job.finished_at);
    setText($("#jv-elapsed-label", root), live ? "Elapsed" : "Duration");
    setText($("#jv-elapsed", root), started ? duration(((finished || now) - started) / 1000) : "—");
    setText($("#jv-tps", root), rate(this.tileRate(now)));
    setText($("#jv-rps", root), rate(this.rayRate(now)));
    setText($("#jv-rays", root), count(job.stats.rays));
    setText($("#jv-worker-s", root), duration(job.stats.worker_seconds));
    setText($("#jv-prepass-s", root), job.prepass_s == null ? "none" : duration(job.prepass_s));
    setText($("#jv-submitted", root), localTime(ms(job.created_at)));
    const error = $("#jv-error", root);
    const why = !live && job.error ? job.error : ""; // a retried job's old error is history
    error.hidden = !why;
    setText(error, why ? `Failed: ${why}` : "");

    for (const fmt of ["png", "exr"]) {
      const link = $(`#jv-${fmt}`, root);
      link.hidden = job.status !== "done";
      link.href = `${API}/jobs/${job.id}/image?format=${fmt}`;
      link.download = `${job.name || job.id}.${fmt}`;
    }
    const who = this.rendering.map((w) => `tile ${w.current.tile} on ${w.host || w.id} (pid ${w.pid ?? "?"})`);
    setText($("#jv-now", root), paused
      ? `Paused: workers take no new tile of it${who.length ? ` (finishing: ${who.join(", ")})` : ""}.`
      : live ? (who.length ? `Rendering now: ${who.join(", ")}` : job.status === "queued" ? "Waiting for a worker…" : "")
      : "");
  }
}

/** The pass a job's grid is of: a progressive job's being rendered (its last, once done). */
const passShown = (job) => (job.progressive ? Math.max(1, Math.min(job.pass + 1, job.passes)) : 1);

/** A live progressive job whose last pass over was not its last: /tiles listing every tile then
 * means the next has not begun (the assembler begins it). */
const betweenPasses = (job) => job.progressive && isLive(job.status) && !job.finishing
  && job.pass >= 1 && job.pass < job.passes;
