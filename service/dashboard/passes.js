// A progressive job in the job view (farm-api.md: POST /jobs?progressive=true): the pass it is in
// ("pass 2 of 5", "finishing" once asked to end after it) and its convergence map (samples.png:
// each pixel's samples over the most it may take), shown instead of the image at a click and
// fetched again as tiles and passes come in. Plain jobs show none of it.

import { API } from "./api.js";
import { $, passText, setText } from "./util.js";

const MAP_GAP_MS = 1000; // samples.png at most this often while tiles come in

export class PassView {
  /** view: the JobView (its job, render); canvas: the image's, which the map stands in for. */
  constructor(root, view, canvas) {
    this.root = root;
    this.view = view;
    this.canvas = canvas;
    this.img = $("#jv-samples", root);
    this.img.addEventListener("load", () => this.loaded(true));
    this.img.addEventListener("error", () => this.loaded(false));
    $("#jv-show-image", root).addEventListener("click", () => this.show(false));
    $("#jv-show-samples", root).addEventListener("click", () => this.show(true));
    this.reset();
  }

  /** A new job in the view (or none): the image again, no map fetched. */
  reset() {
    clearTimeout(this.timer);
    Object.assign(this, { samples: false, timer: 0, loading: false, again: false, lastAt: 0, version: "" });
    this.img.removeAttribute("src");
    delete this.img.dataset.loaded;
  }

  show(samples) {
    this.samples = samples;
    if (samples) this.fetchSoon(true);
    this.view.render();
  }

  /** Tiles, a pass or the status came in: a newer map, if it is shown. */
  changed() { if (this.samples) this.fetchSoon(); }

  fetchSoon(now = false) {
    if (this.loading) { this.again = true; return; }
    if (this.timer && !now) return;
    clearTimeout(this.timer);
    const wait = now ? 0 : Math.max(0, this.lastAt + MAP_GAP_MS - performance.now());
    this.timer = setTimeout(() => this.fetch(), wait);
  }

  fetch() {
    const job = this.view.job;
    this.timer = 0;
    if (!job || !job.progressive || !this.samples) return;
    const version = `${job.pass}-${job.tiles_done}-${job.status}`; // what the map is as of
    if (version === this.version && this.img.dataset.loaded) return;
    this.version = version;
    this.loading = true;
    this.img.src = `${API}/jobs/${job.id}/samples.png?v=${encodeURIComponent(version)}`;
  }

  loaded(ok) {
    if (!this.img.getAttribute("src")) return; // reset meanwhile
    this.loading = false;
    this.lastAt = performance.now();
    if (ok) this.img.dataset.loaded = "1";
    else this.version = ""; // the API was away: the same map again, after the gap
    if (this.again || !ok) { this.again = false; this.changed(); }
  }

  draw() {
    const root = this.root, job = this.view.job;
    const progressive = !!(job && job.progressive);
    const line = $("#jv-pass", root);
    line.hidden = !progressive;
    setText(line, progressive ? passText(job) : "");
    if (progressive) Object.assign(line.dataset, { pass: job.pass, passes: job.passes, finishing: job.finishing ? "1" : "" });
    $("#jv-map", root).hidden = !progressive;
    const samples = progressive && this.samples;
    $("#jv-show-image", root).setAttribute("aria-pressed", String(!samples));
    $("#jv-show-samples", root).setAttribute("aria-pressed", String(samples));
    $("#jv-legend", root).hidden = samples;
    $("#jv-samples-legend", root).hidden = !samples;
    $("#jv-legend-earlier", root).hidden = !progressive;
    this.canvas.hidden = samples;
    this.img.hidden = !samples;
    if (samples) { // the canvas's size: the map is the preview's pixels, enlarged the same
      this.img.style.width = this.canvas.style.width;
      this.img.style.height = this.canvas.style.height;
    }
  }
}
