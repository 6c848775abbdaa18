// The workers seen in the last hour: live ones first, dead ones kept and marked dead.

import { serverNow } from "./api.js";
import { ago, count, duration, el, ms, rate, setText, shortId } from "./util.js";

export class WorkerTable {
  constructor(tbody, summary, onPickJob) {
    this.tbody = tbody;
    this.summary = summary;
    this.rows = new Map();
    this.workers = [];
    this.jobNames = new Map();
    tbody.addEventListener("click", (ev) => {
      const link = ev.target.closest("a[data-job]");
      if (link) { ev.preventDefault(); onPickJob(link.dataset.job); }
    });
  }

  set(workers) {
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
      this.tbody.append(el("tr", { class: "empty-row" }, el("td", { colspan: 5 },
        "No workers yet. Start one with ", el("code", {}, "rayfarm worker"), ".")));
    } else if (workers.length && empty) empty.remove();
    this.draw();
  }

  setJobNames(jobs) { this.jobNames = new Map(jobs.map((j) => [j.id, j.name])); }

  makeRow(w) {
    const c = {
      state: el("span", { class: "badge" }), host: el("span", { class: "worker-host" }),
      sub: el("div", { class: "muted small" }), current: el("td"),
      tiles: el("td", { class: "num" }), rps: el("td", { class: "num" }), beat: el("td", { class: "num" }),
    };
    const tr = el("tr", { dataset: { worker: w.id } },
      el("td", {}, el("div", { class: "nowrap" }, c.host, " ", c.state), c.sub), c.current, c.tiles, c.rps, c.beat);
    return { tr, c, w };
  }

  draw() {
    const now = serverNow();
    for (const row of this.rows.values()) {
      const { w, c, tr } = row;
      tr.dataset.alive = w.alive ? "1" : "0";
      tr.classList.toggle("dead", !w.alive);
      setText(c.host, w.host || w.id);
      c.host.title = w.id;
      setText(c.state, w.alive ? (w.current ? "busy" : "idle") : "dead");
      c.state.className = `badge ${w.alive ? (w.current ? "busy" : "idle") : "dead"}`;
      const started = ms(w.started_at);
      const up = started ? ` · up ${duration(((w.alive ? now : ms(w.last_heartbeat)) - started) / 1000)}` : "";
      setText(c.sub, `pid ${w.pid ?? "?"}${up}`);
      const cur = w.current; // a dead worker's tile goes back to the queue once its lease ends
      const link = c.current.querySelector("a");
      if (cur) {
        if (!link || link.dataset.job !== cur.job) {
          c.current.replaceChildren(
            el("div", {}, ""),
            el("a", { href: `#job/${cur.job}`, dataset: { job: cur.job }, class: "small" }));
        }
        setText(c.current.firstChild, `${w.alive ? "" : "had "}tile ${cur.tile}`);
        setText(c.current.lastChild, this.jobNames.get(cur.job) || `job ${shortId(cur.job)}`);
      } else if (link || c.current.textContent !== "—") c.current.replaceChildren("—");
      setText(c.tiles, count(w.tiles_done));
      setText(c.rps, rate(w.rays_per_second));
      setText(c.beat, ago(ms(w.last_heartbeat), now).replace("just now", "now"));
      c.beat.title = w.last_heartbeat || "";
    }
    const alive = this.workers.filter((w) => w.alive).length;
    const dead = this.workers.length - alive;
    setText(this.summary, `${alive} alive${dead ? ` · ${dead} dead` : ""}`);
  }
}
