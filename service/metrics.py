"""Prometheus metrics, read from Redis at scrape time by a custom collector (no counters in this
process: every API replica reports the farm's numbers, and they survive API restarts; the
counters are rf:stats, which the queue's scripts keep). Besides them, this process's own
metrics as prometheus-client makes them (process_*: CPU, memory, open files; python_*: the
interpreter, its garbage collector)."""

from __future__ import annotations

from collections.abc import Iterator

from prometheus_client import (
    GC_COLLECTOR,
    PLATFORM_COLLECTOR,
    PROCESS_COLLECTOR,
    CollectorRegistry,
    generate_latest,
)
from prometheus_client.core import (
    CounterMetricFamily,
    GaugeMetricFamily,
    HistogramMetricFamily,
    Metric,
)
from prometheus_client.registry import Collector

from worker.queue import FINISHED, JOB_SECONDS_BUCKETS, TILE_SECONDS_BUCKETS, Queue, Status


def tile_seconds_buckets(stats: dict[str, float]) -> list[tuple[str, float]]:
    """rf:stats per-bucket counts (`tile_s:<le>`) as Prometheus's cumulative buckets."""
    return cumulative_buckets(stats, "tile_s", TILE_SECONDS_BUCKETS)


def cumulative_buckets(
    stats: dict[str, float], prefix: str, bounds: tuple[float, ...]
) -> list[tuple[str, float]]:
    """rf:stats per-bucket counts (`<prefix>:<le>`) as Prometheus's cumulative buckets."""
    out, running = [], 0.0
    for le in bounds:
        running += stats.get(f"{prefix}:{le}", 0.0)
        out.append((str(le), running))
    running += stats.get(f"{prefix}:+Inf", 0.0)
    out.append(("+Inf", running))
    return out


class FarmCollector(Collector):
    """The farm's metrics, from Redis, each time Prometheus scrapes."""

    def __init__(self, queue: Queue) -> None:
        self.queue = queue

    def describe(self) -> list[Metric]:
        return []  # no scrape at registration time

    def collect(self) -> Iterator[Metric]:
        q = self.queue
        stats = q.stats()
        yield CounterMetricFamily(
            "rayfarm_tiles_done", "Tiles committed by workers", value=stats.get("tiles_done", 0.0)
        )
        yield CounterMetricFamily(
            "rayfarm_rays", "Rays traced in committed tiles", value=stats.get("rays", 0.0)
        )
        buckets = tile_seconds_buckets(stats)
        yield HistogramMetricFamily(
            "rayfarm_tile_seconds",
            "Seconds a worker spent rendering a tile",
            buckets=buckets,
            sum_value=stats.get("tile_s_sum", 0.0),
        )
        yield GaugeMetricFamily(
            "rayfarm_queue_depth", "Tiles queued or being rendered", value=q.queue_depth()
        )
        alive = sum(1 for w in q.workers() if w.get("alive"))
        yield GaugeMetricFamily("rayfarm_workers_alive", "Workers with a heartbeat", value=alive)
        yield CounterMetricFamily(
            "rayfarm_dead_letters",
            "Tiles given up on (their job failed)",
            value=stats.get("dead_letters", 0.0),
        )
        jobs = GaugeMetricFamily("rayfarm_jobs", "Jobs by status", labels=["status"])
        counts = q.job_counts()
        for status in Status:
            jobs.add_metric([status.value], counts.get(status.value, 0))
        yield jobs
        yield CounterMetricFamily(
            "rayfarm_jobs_submitted", "Jobs submitted", value=stats.get("jobs_submitted", 0.0)
        )
        finished = CounterMetricFamily(
            "rayfarm_jobs_finished", "Jobs finished, by how (done, failed, cancelled)",
            labels=["status"],
        )  # fmt: skip
        for status in FINISHED:
            finished.add_metric([status.value], stats.get(f"jobs_{status.value}", 0.0))
        yield finished
        yield HistogramMetricFamily(
            "rayfarm_job_seconds",
            "Seconds from a job's submission to its image being ready (jobs done)",
            buckets=cumulative_buckets(stats, "job_s", JOB_SECONDS_BUCKETS),
            sum_value=stats.get("job_s_sum", 0.0),
        )
        tiles = GaugeMetricFamily(
            "rayfarm_tiles", "Outstanding tiles of the live jobs, by state", labels=["state"]
        )
        for state, n in q.tile_states().items():
            tiles.add_metric([state], n)
        yield tiles


def metrics_registry(queue: Queue) -> CollectorRegistry:
    """A registry of its own (never the global one) holding the farm collector, and the
    process's own collectors (the ones prometheus-client's global registry has)."""
    registry = CollectorRegistry(auto_describe=False)
    registry.register(FarmCollector(queue))
    for own in (PROCESS_COLLECTOR, PLATFORM_COLLECTOR, GC_COLLECTOR):
        registry.register(own)
    return registry


def render_metrics(registry: CollectorRegistry) -> bytes:
    """The Prometheus text exposition. Blocking (reads Redis): run in a thread."""
    return generate_latest(registry)
