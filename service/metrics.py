"""Prometheus metrics, read from Redis at scrape time by a custom collector (no counters in this
process: every API replica reports the farm's numbers)."""

from __future__ import annotations

from collections.abc import Iterator

from prometheus_client import CollectorRegistry, generate_latest
from prometheus_client.core import (
    CounterMetricFamily,
    GaugeMetricFamily,
    HistogramMetricFamily,
    Metric,
)
from prometheus_client.registry import Collector

from worker.queue import TILE_SECONDS_BUCKETS, Queue, Status


def tile_seconds_buckets(stats: dict[str, float]) -> list[tuple[str, float]]:
    """rf:stats per-bucket counts (`tile_s:<le>`) as Prometheus's cumulative buckets."""
    out, running = [], 0.0
    for le in TILE_SECONDS_BUCKETS:
        running += stats.get(f"tile_s:{le}", 0.0)
        out.append((str(le), running))
    running += stats.get("tile_s:+Inf", 0.0)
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


def metrics_registry(queue: Queue) -> CollectorRegistry:
    """A registry of its own (never the global one) holding the farm collector."""
    registry = CollectorRegistry(auto_describe=False)
    registry.register(FarmCollector(queue))
    return registry


def render_metrics(registry: CollectorRegistry) -> bytes:
    """The Prometheus text exposition. Blocking (reads Redis): run in a thread."""
    return generate_latest(registry)
