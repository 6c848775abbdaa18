// The job list, newest first: one row per job, updated in place.

import { serverNow } from "./api.js";
import {
  ago, duration, el, etaText, isLive, jobLabel, localTime, ms, passText, percent, setText,
} from "./util.js";

export class JobList {
  constructor(tbody, onPick) {
    this.tbody = tbody;
    this.rows = new Map(); // job id → {tr, cells}
    this.jobs = [];
    this.selected = null;
    this.fetchedAt = 0;
    tbody.addEventListener("click", (ev) => {
      const tr = ev.target.closest("tr[data-job]");
      if (tr && !ev.target.closest("a")) onPick(tr.dataset.job);
    });
    tbody.addEventListener("keydown", (ev) => {
      const tr = ev.target.closest("tr[data-job]");
      if (tr && (ev.key === "Enter" || ev.key === " ")) { ev.preventDefault(); onPick(tr.dataset.job); }
    });
  }

  set(jobs) {
    this.jobs = jobs;
    this.fetchedAt = serverNow();
    const keep = new Set(jobs.map((j) => j.id));
    for (const [id, row] of this.rows) if (!keep.has(id)) { row.tr.remove(); this.rows.delete(id); }
    let prev = null;
    for (const job of jobs) {
      let row = this.rows.get(job.id);
      if (!row) this.rows.set(job.id, (row = this.makeRow(job)));
      row.job = job;
      const want = prev ? prev.nextSibling : this.tbody.firstChild;
      if (row.tr !== want) this.tbody.insertBefore(row.tr, want);
      prev = row.tr;
    }
    const empty = this.tbody.querySelector(".empty-row");
    if (!jobs.length && !empty) {
      this.tbody.append(el("tr", { class: "empty-row" },
        el("td", { colspan: 6 }, "No jobs yet — submit a scene to start one.")));
    } else if (jobs.length && empty) empty.remove();
    this.draw();
  }

  /** A job changed elsewhere (the job view has fresher numbers). */
  update(job) {
    const row = this.rows.get(job.id);
    if (!row) return;
    row.job = job;
    this.jobs = this.jobs.map((j) => (j.id === job.id ? job : j));
    this.drawRow(row, serverNow());
  }

  select(id) {
    this.selected = id;
    for (const [jid, row] of this.rows) row.tr.classList.toggle("selected", jid === id);
  }

  makeRow(job) {
    const c = {
      name: el("div", { class: "job-name" }), id: el("div", { class: "muted mono small" }),
      status: el("span", { class: "badge" }), bar: el("div", { class: "bar-fill" }),
      pct: el("span", { class: "small" }), pass: el("div", { class: "muted small job-pass" }),
      eta: el("td", { class: "num" }),
      submitted: el("td"), took: el("td", { class: "num" }),
    };
    const tr = el("tr", { dataset: { job: job.id }, tabindex: 0, title: "Open this job" },
      el("td", {}, c.name, c.id),
      el("td", {}, c.status),
      el("td", { class: "progress-cell" }, el("div", { class: "bar" }, c.bar), c.pct, c.pass),
      c.eta, c.submitted, c.took);
    if (job.id === this.selected) tr.classList.add("selected");
    return { tr, c, job };
  }

  draw() {
    const now = serverNow();
    for (const row of this.rows.values()) this.drawRow(row, now);
  }

  drawRow(row, now) {
    const { job, c } = row;
    row.tr.dataset.status = job.status;
    setText(c.name, jobLabel(job));
    setText(c.id, `${job.id} · ${job.width}×${job.height}`);
    setText(c.status, job.status);
    c.status.className = `badge ${job.status}`;
    c.status.title = job.error || "";
    c.bar.style.width = `${(job.progress || 0) * 100}%`;
    c.bar.className = `bar-fill ${job.status}`;
    setText(c.pct, `${percent(job.progress)} · ${job.tiles_done}/${job.tiles_total}`);
    setText(c.pass, passText(job)); // a progressive job's
    c.pass.hidden = !job.progressive;
    const eta = job.eta_s == null ? null : Math.max(0, job.eta_s - (now - this.fetchedAt) / 1000);
    setText(c.eta, job.status === "paused" ? "paused" : isLive(job.status) ? etaText(eta) : "—");
    const created = ms(job.created_at), started = ms(job.started_at);
    setText(c.submitted, ago(created, now));
    c.submitted.title = localTime(created);
    const end = ms(job.finished_at) || (isLive(job.status) ? now : null);
    setText(c.took, started && end ? duration((end - started) / 1000) : "—");
  }

  counts() {
    const out = { queued: 0, rendering: 0 };
    for (const j of this.jobs) if (j.status in out) out[j.status]++;
    return out;
  }

  anyLive() { return this.jobs.some((j) => isLive(j.status)); }
}
