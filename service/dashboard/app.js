// The dashboard: wires the job list, the job view, workers, the chart and the submit form to the
// API. Live over SSE (/api/v1/events for the farm, the open job's own stream); the only polls are
// /workers every 2 s (for an admin), the farm's throughput every 2 s (the last minutes of it at
// once when the page opens, and whatever a hidden tab missed when it shows again) and the job
// list on status events (and every 2 s while jobs are live). Nothing is asked of the API before
// the page is signed in (signin.js).

import { Stream, api, whenUnauthorized } from "./api.js";
import { HISTORY_S, ThroughputChart } from "./chart.js";
import { JobList } from "./jobs.js";
import { JobView } from "./jobview.js";
import { sessionEnded, showSession, signIn } from "./signin.js";
import { SubmitForm } from "./submit.js";
import { $, count, isLive, rate, setText } from "./util.js";
import { GRACE_S, WorkerTable } from "./workers.js";

const POLL_MS = 2000;

const streams = { farm: "connecting", job: "live" };
function streamState(which, state) {
  streams[which] = state;
  const worst = Object.values(streams).includes("reconnecting") ? "reconnecting" : streams.farm;
  const conn = $("#conn");
  conn.dataset.state = worst;
  setText(conn, { live: "live", reconnecting: "reconnecting…" }[worst] || "connecting…");
  conn.title = worst === "live" ? "Receiving events from the farm"
    : "The connection to the API dropped; reconnecting by itself";
}

const pick = (id) => { location.hash = `#job/${id}`; };
const list = new JobList($("#jobs"), pick);
const view = new JobView($("#job-view"), {
  onStreamState: (state) => streamState("job", state),
  onChange: (job) => { list.update(job); summary(); },
  onDeleted: () => { location.hash = ""; refreshJobs(); },
});
const workers = new WorkerTable($("#workers"), $("#workers-count"), pick, {
  onDrained: () => pollWorkers(),
  onError: (msg) => { setText($("#workers-error"), msg); $("#workers-error").hidden = !msg; },
});
const chart = new ThroughputChart($("#chart"));
new SubmitForm($("#submit-form"), { onSubmitted: (job) => { refreshJobs(); pick(job.id); } });

function route() {
  const m = location.hash.match(/^#job\/([\w-]+)$/);
  $("#job-empty").hidden = !!m;
  if (m) {
    view.open(m[1]);
  } else {
    view.clear();
    view.root.hidden = true;
    streamState("job", "live");
  }
  list.select(m ? m[1] : null);
}
window.addEventListener("hashchange", route);
$("#jv-close").addEventListener("click", () => { location.hash = ""; });

// -- the job list ---------------------------------------------------------------------------------
let listed = false, refreshing = null, refreshAgain = false;

async function refreshJobs() {
  if (refreshing) { refreshAgain = true; return; }
  refreshing = (async () => {
    try {
      const jobs = await api("/jobs?limit=100");
      list.set(jobs);
      workers.setJobNames(jobs);
      if (!listed && !location.hash) autoOpen(jobs);
      listed = true;
      summary();
    } catch (e) { /* the stream's state says why; the next event or tick tries again */ }
  })();
  await refreshing;
  refreshing = null;
  if (refreshAgain) { refreshAgain = false; refreshJobs(); }
}

/** On first load without a job in the address: show what the farm is busy with. */
function autoOpen(jobs) {
  const job = jobs.find((j) => j.status === "rendering") || jobs.find((j) => isLive(j.status));
  if (job) { history.replaceState(null, "", `#job/${job.id}`); route(); }
}

let statusTimer = 0;
function onFarmStatus() { // coalesce bursts of status events into one listing
  clearTimeout(statusTimer);
  statusTimer = setTimeout(refreshJobs, 150);
}

// -- the farm's throughput: its counters' history, then their totals at each poll ---------------
let throughputAt = 0; // performance.now() of the last answer (0: none yet)

async function pollThroughput() {
  // the first poll asks for the chart's whole window; later ones for what came since the last
  // answer (a tab hidden for minutes gets the history it missed), never less than 10 s
  const gap = throughputAt ? (performance.now() - throughputAt) / 1000 + 5 : HISTORY_S;
  const since = Math.ceil(Math.min(HISTORY_S, Math.max(10, gap)));
  try {
    chart.feed(await api(`/throughput?since_s=${since}`));
    throughputAt = performance.now();
    summary();
  } catch (e) { /* the next tick tries again */ }
}

// -- workers (an admin's view: a user's token sees its own jobs only) -----------------------------
let showWorkers = true;
async function pollWorkers() {
  if (!showWorkers) return;
  try {
    const ws = await api(`/workers?since_s=${GRACE_S}`); // the dead ones within the grace
    workers.set(ws);
    view.setWorkers(ws);
    $("#workers-card").classList.remove("stale");
  } catch (e) {
    $("#workers-card").classList.add("stale");
  }
  summary();
}

function summary() {
  const alive = workers.workers.filter((w) => w.alive).length;
  const c = list.counts(), now = chart.current();
  setText($("#sum-workers"), alive);
  setText($("#sum-rendering"), c.rendering);
  setText($("#sum-queued"), c.queued);
  setText($("#sum-tps"), rate(now.tiles));
  setText($("#sum-rps"), count(now.rays, 3));
}

// -- live, once signed in -----------------------------------------------------------------------
function start(me) {
  showSession(me);
  whenUnauthorized(sessionEnded);
  showWorkers = me.role === "admin";
  $("#workers-card").hidden = !showWorkers;
  new Stream("/events", { status: onFarmStatus }, (state) => {
    streamState("farm", state);
    if (state !== "live") return;
    refreshJobs(); // catch up on what we missed
    pollWorkers();
    if (view.pendingId && !view.job) { // the job could not be loaded while the API was away
      const id = view.pendingId;
      view.clear();
      view.open(id);
    }
  });

  setInterval(() => {
    if (document.hidden) return;
    pollWorkers();
    pollThroughput();
    if (list.anyLive()) refreshJobs();
  }, POLL_MS);

  setInterval(() => { // clocks: ages, durations, ETAs
    if (document.hidden) return;
    list.draw();
    workers.draw();
    view.tick();
  }, 1000);

  document.addEventListener("visibilitychange", () => {
    if (!document.hidden) { refreshJobs(); pollWorkers(); pollThroughput(); }
  });

  route();
  refreshJobs();
  pollWorkers();
  pollThroughput();
}

signIn().then(start);
