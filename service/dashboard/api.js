// The API: JSON requests, the server's clock, and event streams that say how they are doing.

export const API = "/api/v1";

// The server's clock minus ours (from the Date header), so that "5 s ago" and elapsed times are
// right when the browser's clock is off; ignored when small (the header has 1 s resolution).
let clockOffset = 0;
export const serverNow = () => Date.now() + clockOffset;

function noteClock(response) {
  const date = Date.parse(response.headers.get("date") || "");
  if (Number.isFinite(date)) {
    const offset = date + 500 - Date.now();
    clockOffset = Math.abs(offset) > 2000 ? offset : 0;
  }
}

export class ApiError extends Error {
  constructor(status, body) {
    super((body && body.detail) || `HTTP ${status}`);
    this.status = status; // 0: the API could not be reached
    this.body = body || {};
  }
}

// What to do when the API answers 401 (the session ended): signin.js sets it.
let onUnauthorized = () => {};
export const whenUnauthorized = (fn) => { onUnauthorized = fn; };

/** fetch + JSON; throws ApiError (status 0 when the API is unreachable). */
export async function api(path, options = {}) {
  let response;
  try {
    response = await fetch(API + path, { cache: "no-store", ...options });
  } catch (e) {
    throw new ApiError(0, { detail: "cannot reach the farm's API" });
  }
  noteClock(response);
  const text = await response.text();
  let body = null;
  try { body = text ? JSON.parse(text) : null; } catch (e) { body = { detail: text }; }
  if (!response.ok) {
    if (response.status === 401 && path !== "/session") onUnauthorized();
    throw new ApiError(response.status, body);
  }
  return body;
}

/**
 * An EventSource that reports "live" / "reconnecting" and re-creates itself if the browser gives
 * up on it (it does on an HTTP error answer). While the connection merely drops, EventSource
 * reconnects by itself after the server's `retry:` and sends Last-Event-ID, so the server resumes
 * right after the last event seen.
 */
export class Stream {
  constructor(path, handlers, onState = () => {}, stillThere = async () => true, after = "") {
    this.path = path;
    this.handlers = handlers; // {eventName: (data, id) => void}
    this.onState = onState;
    this.stillThere = stillThere; // false: stop trying (the job was deleted, say)
    this.closed = false;
    this.backoff = 1000;
    this.lastId = after; // resume point: a new EventSource sends no Last-Event-ID, so ?last_event_id=
    this.open();
  }

  open() {
    const url = API + this.path + (this.lastId ? `?last_event_id=${encodeURIComponent(this.lastId)}` : "");
    const es = (this.es = new EventSource(url));
    es.onopen = () => { this.backoff = 1000; this.onState("live"); };
    es.onerror = () => {
      if (this.closed) return;
      this.onState("reconnecting");
      if (es.readyState === EventSource.CLOSED) {
        setTimeout(async () => {
          if (this.closed) return;
          if (await this.stillThere().catch(() => true)) this.open();
          else { this.close(); this.onState("gone"); }
        }, this.backoff);
        this.backoff = Math.min(this.backoff * 2, 15000);
      }
    };
    for (const [name, fn] of Object.entries(this.handlers)) {
      es.addEventListener(name, (ev) => {
        if (ev.lastEventId) this.lastId = ev.lastEventId;
        fn(JSON.parse(ev.data), ev.lastEventId);
      });
    }
  }

  close() {
    this.closed = true;
    this.es.close();
  }
}

/** The server time (epoch ms) of an SSE id, which is a Redis stream id "ms-seq". */
export const eventTime = (id) => parseInt(id, 10) || 0;
