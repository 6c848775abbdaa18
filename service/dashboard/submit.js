// Submitting a scene from the browser (pick or drop a file), and saying plainly what is wrong.

import { api } from "./api.js";
import { $, el, setText } from "./util.js";

const TITLES = {
  0: "Could not reach the farm",
  400: "The upload could not be read",
  413: "The upload is too large",
  415: "The farm cannot read this kind of file",
  422: "The scene was not accepted",
};

const WORDS = {
  body: "the upload", scene: "the scene file", document: "the scene document", zip: "the zip file",
  assets: "the attached files", tile_size: "tile size", fov_y_deg: "field of view (degrees)",
  max_depth: "maximum ray depth", spp: "samples per pixel", look_at: "look-at point",
};

const SINGULAR = { vertices: "vertex", indices: "index", status: "status" };

/** "objects.1.material" → "objects.1 › material" (the API's 0-based index, as the CLI, rayfarm
 * render and the scene file's own order count); "assets:meshes/a.obj" → "file “meshes/a.obj”" */
export function place(loc) {
  if (!loc) return "";
  const parts = [];
  for (const token of String(loc).split(".")) {
    const prev = parts[parts.length - 1];
    const file = token.match(/^(?:assets|zip):(.+)$/);
    if (file) parts.push(`file “${file[1]}”`);
    else if (/^\d+$/.test(token) && prev && prev.plural) {
      parts[parts.length - 1] = { text: `${prev.token}.${token}`, path: true };
    } else if (prev && prev.keyed) {
      parts[parts.length - 1] = { text: `${prev.singular} “${token}”` };
    } else if (/^(query|path|form)$/.test(token) && !parts.length) {
      continue; // where in the request matters less than which field
    } else {
      const word = WORDS[token] || token.replace(/_/g, " ");
      const plural = /[^s]s$/.test(token) && !WORDS[token];
      const singular = SINGULAR[token] || word.replace(/s$/, "");
      parts.push({ text: word, plural, keyed: token === "materials", singular, token });
    }
  }
  return parts.map((p) => (typeof p === "string" ? p : p.text)).join(" › ");
}

const sentence = (s) => (s ? s[0].toUpperCase() + s.slice(1) : s);
// a place that starts with a field path ("objects.1 › radius") keeps it as the API wrote it
const heading = (s) => (/^\w+\.\d/.test(s) ? s : sentence(s));

export function explain(err) {
  const body = err.body || {};
  const status = err.status;
  const title = TITLES[status]
    || (status >= 500 ? `The farm had an internal error (HTTP ${status})` : `The farm said no (HTTP ${status})`);
  const items = (body.errors || []).map((e) => ({ where: place(e.loc), loc: e.loc, msg: e.msg }));
  if (!items.length) items.push({ where: "", loc: "", msg: sentence(body.detail || err.message) });
  return { title, items };
}

export class SubmitForm {
  constructor(form, { onSubmitted }) {
    this.form = form;
    this.onSubmitted = onSubmitted;
    this.input = $("#scene-file", form);
    this.drop = $("#drop", form);
    this.file = null;
    this.input.addEventListener("change", () => this.pick(this.input.files[0] || null));
    for (const name of ["dragenter", "dragover"]) {
      this.drop.addEventListener(name, (ev) => { ev.preventDefault(); this.drop.classList.add("over"); });
    }
    for (const name of ["dragleave", "drop"]) {
      this.drop.addEventListener(name, () => this.drop.classList.remove("over"));
    }
    this.drop.addEventListener("drop", (ev) => {
      ev.preventDefault();
      const file = ev.dataTransfer.files[0];
      if (file) this.pick(file);
    });
    form.addEventListener("submit", (ev) => { ev.preventDefault(); this.send(); });
    this.pick(null);
  }

  pick(file) {
    this.file = file;
    setText($("#drop-file", this.form), file ? `${file.name} · ${(file.size / 1024).toFixed(1)} KiB` : "");
    this.drop.classList.toggle("has-file", !!file);
    $("#submit-btn", this.form).disabled = !file;
    if (file) this.showErrors(null);
  }

  async send() {
    if (!this.file) return;
    const button = $("#submit-btn", this.form);
    const data = new FormData();
    data.append("scene", this.file, this.file.name);
    for (const name of ["name", "tile_size", "priority"]) {
      const value = this.form.elements[name].value.trim();
      if (value) data.append(name, value);
    }
    if (this.form.elements.progressive.checked) data.append("progressive", "true");
    button.disabled = true;
    setText(button, "Uploading…");
    this.showErrors(null);
    setText($("#submit-ok", this.form), "");
    try {
      const job = await api("/jobs", { method: "POST", body: data });
      setText($("#submit-ok", this.form), `Submitted ${job.name ? `“${job.name}”` : "the scene"} as job ${job.id}.`);
      this.input.value = "";
      this.pick(null);
      this.onSubmitted(job);
    } catch (err) {
      this.showErrors(explain(err));
    } finally {
      setText(button, "Submit");
      button.disabled = !this.file;
    }
  }

  showErrors(info) {
    const box = $("#submit-errors", this.form);
    box.hidden = !info;
    box.replaceChildren();
    if (!info) return;
    box.append(el("strong", {}, info.title));
    box.append(el("ul", {}, ...info.items.map((i) => el("li", {},
      i.where ? el("span", { class: "where", title: i.loc }, `${heading(i.where)}: `) : null,
      i.where ? i.msg : sentence(i.msg)))));
  }
}
