"""GET /api/v1/throughput (issue 14, item 4): the farm's running totals of tiles done and rays
sampled into rf:history by the API's assembler (worker/history.py), so the dashboard's chart
is filled from recent history when a page opens. Real API servers (the history sampled every
0.2 s here), real worker threads, the real Redis: samples appear as tiles commit, two API
processes sampling the same Redis write one sample per period between them, and since_s is
checked (422, never 5xx); any valid token may read it, none is a 401."""

from __future__ import annotations

import httpx
import pytest
from api_client import NO_PROBE, TILE, submit, wait_status
from farm_harness import ApiServer, wait_for

from scenes import feature_scene
from service.settings import Settings
from worker.history import KEEP_S
from worker.keys import K_STATS

PERIOD_S = 0.2
PERIOD_MS = round(PERIOD_S * 1000)


@pytest.fixture(scope="module")
def farm(redis_server, tmp_path_factory):
    """Overrides conftest.py's: the same server, its history sampled every PERIOD_S."""
    settings = Settings(redis_url=redis_server.url, data_dir=tmp_path_factory.mktemp("data"),
                        default_tile=TILE, probe_tiles=NO_PROBE, assemble_interval_s=0.05,
                        history_period_s=PERIOD_S)  # fmt: skip
    server = ApiServer(settings).start()
    yield server, settings
    server.stop()


def throughput(api: httpx.Client, since_s: float = KEEP_S) -> dict:
    r = api.get("/api/v1/throughput", params={"since_s": since_s})
    assert r.status_code == 200, r.text
    return r.json()


def gaps_ms(samples: list[dict]) -> list[int]:
    """Milliseconds between consecutive samples (their times are Redis's, in whole ms)."""
    return [round(b["t"] * 1000) - round(a["t"] * 1000)
            for a, b in zip(samples, samples[1:], strict=False)]  # fmt: skip


def test_samples_of_the_farm_totals_appear_as_tiles_commit(api, start_worker, redis_client):
    """On a flushed Redis the first sample says 0; after a job of 12 tiles rendered by a real
    worker a sample says 12 tiles and the job's rays, which are the farm counters' (rf:stats);
    samples come oldest first, a period apart at least, their totals never going down; `now` is
    the totals at the time of the answer."""
    first = wait_for(lambda: throughput(api)["samples"], 10, "a first sample")
    assert (first[0]["tiles_done"], first[0]["rays"]) == (0, 0)
    job = submit(api, feature_scene(64, 48), tile_size=16)
    assert job["tiles_total"] == 12
    start_worker(max_tiles=12).join(60)
    done = wait_status(api, job["id"])
    rays = done["stats"]["rays"]
    assert rays > 0 and int(redis_client.hget(K_STATS, "rays")) == rays

    def caught_up():
        body = throughput(api)
        samples = body["samples"]
        # the last commit's sample, and (for since_s below) samples older than a second: a
        # fast render of the job can be over in less
        ok = samples[-1]["tiles_done"] == 12 and samples[-1]["t"] - samples[0]["t"] > 1.5
        return body if ok else None

    body = wait_for(caught_up, 10, "a sample after the last commit, 1.5 s after the first")
    samples = body["samples"]
    assert body["period_s"] == PERIOD_S
    assert samples[-1] == {"t": samples[-1]["t"], "tiles_done": 12, "rays": rays}
    assert samples[0]["t"] <= first[-1]["t"]  # nothing older was lost meanwhile
    assert all(g >= PERIOD_MS for g in gaps_ms(samples)), gaps_ms(samples)
    for a, b in zip(samples, samples[1:], strict=False):
        assert a["tiles_done"] <= b["tiles_done"] and a["rays"] <= b["rays"]
    now = body["now"]
    assert (now["tiles_done"], now["rays"]) == (12, rays) and now["t"] >= samples[-1]["t"]

    recent = throughput(api, since_s=1.0)  # only the last second's
    assert recent["samples"] and len(recent["samples"]) < len(samples)
    assert all(recent["now"]["t"] - s["t"] <= 1.0 for s in recent["samples"])


def test_two_api_processes_write_one_sample_per_period_between_them(farm, api):
    """A second API process on the same Redis samples too (each tries four times a period):
    the samples stay a period apart at least, never doubled."""
    server, _ = farm
    second = ApiServer(server.settings).start()  # the same admin token
    try:
        with second.client() as other:
            start = throughput(other)["now"]["t"]  # the second one is sampling by now

            def sixteen():
                later = [s for s in throughput(api)["samples"] if s["t"] > start]
                return later if len(later) >= 16 else None

            samples = wait_for(sixteen, 30, "16 samples with two API processes")
    finally:
        second.stop()
    gaps = gaps_ms(samples)
    assert all(g >= PERIOD_MS for g in gaps), gaps


@pytest.mark.parametrize("since_s", ["0", "-1", "1800.5", "1e9", "nan", "inf", "-inf", "abc", ""])
def test_a_bad_since_s_is_a_422(api, since_s):
    r = api.get("/api/v1/throughput", params={"since_s": since_s})
    assert r.status_code == 422, r.text
    assert [e["loc"] for e in r.json()["errors"]] == ["query.since_s"]


def test_since_s_at_its_bounds_and_by_default(api):
    for since_s in ("0.001", "1800"):
        assert api.get("/api/v1/throughput", params={"since_s": since_s}).status_code == 200
    body = api.get("/api/v1/throughput").json()  # 300 s
    assert set(body) == {"period_s", "now", "samples"}


def test_any_valid_token_reads_it_and_none_is_a_401(farm, api):
    server, _ = farm
    assert httpx.get(server.url + "/api/v1/throughput").status_code == 401
    bad = {"Authorization": "Bearer " + "x" * 43}
    assert httpx.get(server.url + "/api/v1/throughput", headers=bad).status_code == 401
    with server.client(token=server.user_token("viewer")) as user:
        r = user.get("/api/v1/throughput", params={"since_s": 60})
    assert r.status_code == 200 and set(r.json()["now"]) == {"t", "tiles_done", "rays"}
