// The workers (an admin's view): live ones first, each with what it is doing or why it is not
// (idle, draining, exited, gone), and a Drain button; a dead worker stays listed for GRACE_S
// after its last heartbeat, then leaves the list (the API is asked for no older ones either).

import { api, serverNow } from "./api.js";
import { ago, count, duration, el, ms, rate, setText, shortId } from "./util.js";

export const GRACE_S = 60;
const NAME_CHARS = 40; // a job's name in the Doing column is cut to this (the whole in its title)

export class WorkerTable {
  constructor(tbody, summary, onPickJob, { onDrained = () => {}, onError = () => {} } = {}) {
    this.tbody = tbody;
    this.summary = summary;
    this.rows = new Map();
    this.workers = [];
    this.jobNames = new Map();
    this.jobs = [];
    this.onDrained = onDrained;
    this.onError = onError; // (message or "") for the card's note
    tbody.addEventListener("click", (ev) => {
      const link = ev.target.closest("a[data-job]");
      if (link) { ev.preventDefault(); onPickJob(link.dataset.job); }
      const drain = ev.target.closest("button[data-drain]");
      if (drain) this.drain(drain.dataset.drain, drain);
    });
  }

  /** From GET /workers: the dead ones past the grace are left out. */
  set(workers) {
    const now = serverNow();
    workers = workers.filter((w) => w.alive || now - (ms(w.last_heartbeat) || 0) <= GRACE_S * 1000);
    this.workers = workers;
    const keep = new Set(workers.map((w) => w.id));
    for (const [id, row] of this.rows) if (!keep.has(id)) { row.tr.remove(); this.rows.delete(id); }
    let prev = null;
    for (const w of workers) {
      let row = this.rows.get(w.id);
      if (!row) this.rows.set(w.id, (row = this.makeRow(w)));
      row.w = w;
      const want = prev ? prev.nextSibling : this.tbody.firstChild;
      if (row.tr !== want) this.tbody.insertBefore(row.tr, want);
      prev = row.tr;
    }
    const empty = this.tbody.querySelector(".empty-row");
    if (!workers.length && !empty) {
      this.tbody.append(el("tr", { class: "empty-row" }, el("td", { colspan: 6 },
        "No workers. Start one with ", el("code", {}, "rayfarm worker"), ".")));
    } else if (workers.length && empty) empty.remove();
    this.draw();
  }

  setJobNames(jobs) {
    this.jobs = jobs;
    this.jobNames = new Map(jobs.map((j) => [j.id, j.name]));
  }

  makeRow(w) {
    const c = {
      state: el("span", { class: "badge" }), host: el("span", { class: "worker-host" }),
      sub: el("div", { class: "muted small" }), current: el("td"),
      tiles: el("td", { class: "num" }), rps: el("td", { class: "num" }), beat: el("td", { class: "num" }),
      drain: el("button", { type: "button", class: "small", dataset: { drain: w.id },
        title: "Finish the current tile, take no more, exit" }, "Drain"),
    };
    const tr = el("tr", { dataset: { worker: w.id } },
      el("td", {}, el("div", {}, c.host, c.state), c.sub), c.current, c.tiles, c.rps, c.beat,
      el("td", { class: "num" }, c.drain));
    return { tr, c, w };
  }

  /** busy | draining | idle | exited (drained) | gone, and why in words. */
  state(w, now) {
    if (w.alive) {
      if (w.draining) return ["draining", w.current ? "" : "draining: exits now"];
      if (w.current) return ["busy", ""];
      const paused = this.jobs.filter((j) => j.status === "paused").length;
      return ["idle", `idle: no queued tiles${paused ? ` (${paused} paused job${paused > 1 ? "s" : ""})` : ""}`];
    }
    if (w.draining) return ["exited", "exited: drained"];
    if (w.exited_at) return ["exited", "exited: stopped"];
    const beat = ms(w.last_heartbeat);
    const secs = beat ? Math.max(0, Math.round((now - beat) / 1000)) : null;
    return ["gone", `gone: no heartbeat for ${secs == null ? "?" : secs} s`];
  }

  async drain(id, button) {
    button.disabled = true;
    try {
      const w = await api(`/workers/${encodeURIComponent(id)}/drain`, { method: "POST" });
      const row = this.rows.get(id);
      if (row) row.w = { ...row.w, ...w, draining: true };
      this.onError("");
    } catch (e) {
      this.onError(`Cannot drain ${id}: ${e.message}.`);
    }
    button.disabled = false;
    this.draw();
    this.onDrained(id);
  }

  draw() {
    const now = serverNow();
    for (const row of this.rows.values()) {
      const { w, c, tr } = row;
      const [state, why] = this.state(w, now);
      tr.dataset.alive = w.alive ? "1" : "0";
      tr.dataset.state = state;
      tr.classList.toggle("dead", !w.alive);
      setText(c.host, w.host || w.id);
      c.host.title = w.id;
      setText(c.state, state === "gone" ? "dead" : state);
      c.state.className = `badge ${state === "gone" ? "dead" : state}`;
      const started = ms(w.started_at);
      const up = started ? ` · up ${duration(((w.alive ? now : ms(w.last_heartbeat)) - started) / 1000)}` : "";
      setText(c.sub, `pid ${w.pid ?? "?"}${up}`);
      const cur = w.alive ? w.current : null; // a dead worker's tile goes back to the queue
      const link = c.current.querySelector("a");
      if (cur) {
        if (!link || link.dataset.job !== cur.job) {
          c.current.replaceChildren(el("div", { class: "doing" }, ""),
            el("a", { href: `#job/${cur.job}`, dataset: { job: cur.job }, class: "small" }));
        }
        setText(c.current.firstChild, `${w.draining ? "last: " : ""}tile ${cur.tile}`);
        const name = this.jobNames.get(cur.job) || `job ${shortId(cur.job)}`;
        setText(c.current.lastChild, name.length > NAME_CHARS ? `${name.slice(0, NAME_CHARS - 1)}…` : name);
        c.current.lastChild.title = name;
      } else {
        if (link || !c.current.firstChild || !c.current.firstChild.classList.contains("why")) {
          c.current.replaceChildren(el("div", { class: "doing why" }, ""));
        }
        setText(c.current.firstChild, why);
      }
      setText(c.tiles, count(w.tiles_done));
      setText(c.rps, w.alive ? rate(w.rays_per_second) : "—");
      setText(c.beat, ago(ms(w.last_heartbeat), now).replace("just now", "now").replace(" ago", ""));
      c.beat.title = w.last_heartbeat ? `last heartbeat ${w.last_heartbeat}` : "";
      c.drain.hidden = !w.alive || w.draining;
    }
    const alive = this.workers.filter((w) => w.alive).length;
    const dead = this.workers.length - alive;
    setText(this.summary, `${alive} alive${dead ? ` · ${dead} dead` : ""}`);
  }
}
