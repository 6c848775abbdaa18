// Small DOM and formatting helpers.

export const $ = (selector, root = document) => root.querySelector(selector);

/** el("td", {class: "x", title: "y"}, child, "text", ...) */
export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v == null || v === false) continue;
    if (k === "class") node.className = v;
    else if (k === "dataset") Object.assign(node.dataset, v);
    else node.setAttribute(k, v === true ? "" : v);
  }
  node.append(...children.filter((c) => c != null));
  return node;
}

/** Sets textContent only when it changes (keeps the DOM quiet when nothing moved). */
export function setText(node, text) {
  text = String(text);
  if (node.textContent !== text) node.textContent = text;
}

// Not finished: its tiles may still be taken or committed (a paused job's running tiles commit,
// and it can be resumed or cancelled).
export const LIVE = new Set(["queued", "rendering", "paused"]);
export const isLive = (status) => LIVE.has(status);
export const isFinished = (status) => ["done", "failed", "cancelled"].includes(status);

export const ms = (iso) => (iso ? Date.parse(iso) : null);

/** 0.4 s, 12 s, 3 min 20 s, 1 h 05 min */
export function duration(seconds) {
  if (seconds == null || !Number.isFinite(seconds)) return "—";
  seconds = Math.max(0, seconds);
  if (seconds < 10) return `${seconds.toFixed(1)} s`;
  if (seconds < 60) return `${Math.round(seconds)} s`;
  const m = Math.floor(seconds / 60);
  if (m < 60) return `${m} min ${String(Math.round(seconds % 60)).padStart(2, "0")} s`;
  return `${Math.floor(m / 60)} h ${String(m % 60).padStart(2, "0")} min`;
}

export const etaText = (s) => (s == null ? "—" : s < 1 ? "< 1 s" : duration(s));

export function ago(epochMs, now) {
  if (epochMs == null) return "—";
  const s = (now - epochMs) / 1000;
  if (s < 1.5) return "just now";
  if (s < 90) return `${Math.round(s)} s ago`;
  if (s < 5400) return `${Math.round(s / 60)} min ago`;
  if (s < 86400 * 2) return `${Math.round(s / 3600)} h ago`;
  return new Date(epochMs).toLocaleDateString();
}

/** 950, 12.3 k, 4.56 M */
export function count(n, digits = 3) {
  if (n == null || !Number.isFinite(n)) return "—";
  const abs = Math.abs(n);
  for (const [limit, suffix] of [[1e12, " T"], [1e9, " G"], [1e6, " M"], [1e3, " k"]]) {
    if (abs >= limit) return `${(n / limit).toPrecision(digits)}${suffix}`;
  }
  return abs >= 100 || Number.isInteger(n) ? String(Math.round(n)) : n.toPrecision(digits);
}

export const rate = (n) => (n == null || !Number.isFinite(n) ? "—" : count(n, n >= 10 ? 3 : 2));

export const percent = (p) => `${Math.floor((p || 0) * 1000) / 10}%`;

export const localTime = (epochMs) => (epochMs == null ? "" : new Date(epochMs).toLocaleString());

export const shortId = (id) => (id || "").slice(0, 6);

export const jobLabel = (job) => job.name || `job ${shortId(job.id)}`;

/** A progressive job's pass: "pass 2 of 5" (the pass being rendered; "· finishing" once asked to
 * end after it), "pass 3 of 5 · ended early" when done before its last; "" for a plain job. */
export function passText(job) {
  if (!job || !job.progressive) return "";
  const done = job.status === "done";
  const shown = done ? job.pass : Math.min(job.pass + 1, job.passes);
  const note = done ? (job.pass < job.passes ? " · ended early" : "")
    : job.finishing && isLive(job.status) ? " · finishing" : "";
  return `pass ${Math.max(1, shown)} of ${job.passes}${note}`;
}

/** Coalesces calls into one per animation frame. */
export function frameScheduler(fn) {
  let pending = 0;
  return () => {
    if (!pending) pending = requestAnimationFrame(() => { pending = 0; fn(); });
  };
}
