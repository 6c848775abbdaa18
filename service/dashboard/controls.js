// Operating the open job (farm-api.md "Operating jobs"): pause, resume, retry, cancel, delete, a
// progressive job's "good enough" (finish: it ends after its current pass), and a new name or
// priority (PATCH). Each button shows only when the job's status allows it; the
// API's refusals (409 and 422 name why) go to the job view's message area.

import { api } from "./api.js";
import { $, isFinished, isLive } from "./util.js";

const CONFIRM_MS = 4000; // a destructive button's second click must come within this
const PRIORITY = [-1000, 1000];

export class JobControls {
  /** view: the JobView (its job, message, onStatus, reopen); onDeleted(id): the job is gone. */
  constructor(root, view, { onDeleted }) {
    this.root = root;
    this.view = view;
    this.onDeleted = onDeleted;
    this.busy = false;
    this.confirming = null; // "cancel" | "delete", waiting for the second click
    this.confirmTimer = 0;
    this.shownFor = null; // the job (id) the edit fields were filled from
    const on = (id, fn) => $(id, root).addEventListener("click", () => fn());
    on("#jv-finish", () => this.act("finish", "Cannot finish"));
    on("#jv-pause", () => this.act("pause", "Cannot pause"));
    on("#jv-resume", () => this.act("resume", "Cannot resume"));
    on("#jv-retry", () => this.act("retry", "Cannot retry"));
    on("#jv-cancel", () => this.confirmThen("cancel", () => this.act("cancel", "Cannot cancel")));
    on("#jv-delete", () => this.confirmThen("delete", () => this.remove()));
    $("#jv-edit", root).addEventListener("submit", (ev) => { ev.preventDefault(); this.patch(); });
    for (const input of [$("#jv-name", root), $("#jv-priority", root)]) {
      input.addEventListener("input", () => { input.dataset.dirty = "1"; this.draw(); });
    }
  }

  /** A new job in the view (or none): drop pending confirmations, refill the fields. */
  reset() {
    clearTimeout(this.confirmTimer);
    this.confirming = null;
    this.busy = false;
    this.shownFor = null;
  }

  confirmThen(what, fn) {
    if (this.confirming !== what) { // the first click asks; a second one within 4 s confirms
      clearTimeout(this.confirmTimer);
      this.confirming = what;
      this.confirmTimer = setTimeout(() => { this.confirming = null; this.draw(); }, CONFIRM_MS);
      this.draw();
      return;
    }
    clearTimeout(this.confirmTimer);
    this.confirming = null;
    fn();
  }

  async run(fn) {
    if (this.busy || !this.view.job) return;
    this.busy = true;
    this.draw();
    try {
      await fn(this.view.job.id, this.view.gen);
    } finally {
      this.busy = false;
      this.view.render();
    }
  }

  /** POST /jobs/{id}/{action}: the job's new record, or the API's reason. */
  act(action, failure) {
    return this.run(async (id, gen) => {
      let job;
      try {
        job = await api(`/jobs/${id}/${action}`, { method: "POST" });
      } catch (e) {
        if (this.view.gen === gen) this.view.message = `${failure}: ${e.message}.`;
        return;
      }
      if (this.view.gen !== gen) return;
      this.view.message = "";
      if (action === "retry") this.view.reopen(); // a new run: its stream, its tiles, from the top
      else this.view.onStatus({ status: job.status, error: job.error }, false, job);
    });
  }

  remove() {
    return this.run(async (id, gen) => {
      try {
        await api(`/jobs/${id}`, { method: "DELETE" });
      } catch (e) {
        if (this.view.gen === gen) this.view.message = `Cannot delete: ${e.message}.`;
        return;
      }
      this.onDeleted(id);
    });
  }

  /** PATCH the fields that changed: {"name"} and/or {"priority"}. */
  patch() {
    const job = this.view.job;
    if (!job) return;
    const nameInput = $("#jv-name", this.root), prioInput = $("#jv-priority", this.root);
    const body = {};
    const name = nameInput.value.trim();
    if (name !== (job.name || "")) body.name = name;
    if (!prioInput.closest("label").hidden && prioInput.value !== String(job.priority)) {
      const p = Number(prioInput.value);
      if (prioInput.value.trim() === "" || !Number.isInteger(p) || p < PRIORITY[0] || p > PRIORITY[1]) {
        this.view.message = `Priority must be a whole number from ${PRIORITY[0]} to ${PRIORITY[1]}.`;
        this.view.render();
        return;
      }
      body.priority = p;
    }
    if (!Object.keys(body).length) return;
    return this.run(async (id, gen) => {
      let updated;
      try {
        updated = await api(`/jobs/${id}`, {
          method: "PATCH", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body),
        });
      } catch (e) {
        if (this.view.gen === gen) this.view.message = `Cannot change the job: ${e.message}.`;
        return;
      }
      if (this.view.gen !== gen) return;
      this.view.message = "";
      delete nameInput.dataset.dirty;
      delete prioInput.dataset.dirty;
      this.shownFor = null; // refill from the answer
      this.view.onStatus({ status: updated.status, error: updated.error }, false, updated);
    });
  }

  /** Which buttons the job's status allows; the fields show the job unless being edited. */
  draw() {
    const root = this.root, job = this.view.job;
    const show = (id, yes) => { $(id, root).hidden = !yes; $(id, root).disabled = this.busy; };
    const s = job ? job.status : null;
    show("#jv-pause", s === "queued" || s === "rendering");
    show("#jv-resume", s === "paused");
    show("#jv-retry", s === "failed");
    show("#jv-cancel", isLive(s));
    show("#jv-delete", isFinished(s));
    const finish = $("#jv-finish", root); // a live progressive job's, until asked
    finish.hidden = !(job && job.progressive && isLive(s));
    finish.disabled = this.busy || !job || job.finishing;
    finish.textContent = job && job.finishing ? "Finishing…" : "Good enough";
    for (const [what, idle, asking] of [
      ["cancel", "Cancel job", "Click again to cancel"],
      ["delete", "Delete", "Click again to delete"],
    ]) {
      const b = $(`#jv-${what}`, root);
      b.textContent = this.confirming === what ? asking : idle;
      b.classList.toggle("confirm", this.confirming === what);
    }
    const form = $("#jv-edit", root);
    form.hidden = !job;
    if (!job) return;
    const nameInput = $("#jv-name", root), prioInput = $("#jv-priority", root);
    prioInput.closest("label").hidden = !isLive(s); // a finished job takes no more tiles
    const fresh = this.shownFor !== job.id;
    if (fresh || (!nameInput.dataset.dirty && document.activeElement !== nameInput)) {
      nameInput.value = job.name || "";
    }
    if (fresh || (!prioInput.dataset.dirty && document.activeElement !== prioInput)) {
      prioInput.value = String(job.priority);
    }
    if (fresh) { delete nameInput.dataset.dirty; delete prioInput.dataset.dirty; }
    this.shownFor = job.id;
    const changed = nameInput.value.trim() !== (job.name || "")
      || (isLive(s) && prioInput.value !== String(job.priority));
    $("#jv-apply", root).disabled = this.busy || !changed;
  }
}
