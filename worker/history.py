"""The farm's throughput history: its running totals of committed tiles and rays (the rf:stats
counters that worker/lua/commit.lua counts) sampled every few seconds into the capped stream
rf:history, so that a dashboard opened now shows the last minutes at once
(GET /api/v1/throughput). This module is the one that touches rf:history (the keys are
worker/keys.py's).

The sampler is the API's assembler loop (service/assembler.py): every API process calls
`sample()` a few times per period, and the script (worker/lua/history_sample.lua) writes only
when the newest sample is at least `period_s` old, checking and writing in one atomic step; so
two API replicas write one sample per period between them, never two, and the read needs no
dedupe. Times are Redis's clock (TIME, and the entry ids XADD gives): one clock for every
process, whatever their own say. The stream keeps KEEP_S of samples (XADD MAXLEN ~).
"""

from __future__ import annotations

import math
from importlib import resources

import redis

from .keys import K_HISTORY, K_STATS

PERIOD_S = 5.0  # a sample every this many seconds (Settings.history_period_s)
KEEP_S = 1800.0  # the history kept: 30 min; GET /throughput's longest since_s
ATTEMPTS = 4  # sample() calls per period by each process: samples are period_s to 1.25x apart

_LUA = resources.files(__package__) / "lua"
_SAMPLE = (_LUA / "history_sample.lua").read_text(encoding="utf-8")
_READ = (_LUA / "history_read.lua").read_text(encoding="utf-8")


def _s(x) -> str:
    return x.decode() if isinstance(x, bytes) else str(x)


def _int(x) -> int:
    return int(float(_s(x)))


def _sample(t_ms: int, tiles, rays) -> dict:
    return {"t": t_ms / 1000.0, "tiles_done": _int(tiles), "rays": _int(rays)}


class History:
    """The throughput history on one Redis client (a Queue's)."""

    def __init__(self, client: redis.Redis, period_s: float = PERIOD_S) -> None:
        self.r = client
        self.period_s = float(period_s)
        self.maxlen = math.ceil(KEEP_S / self.period_s)  # ~: Redis keeps at least this many
        self._sample = client.register_script(_SAMPLE)
        self._read = client.register_script(_READ)

    def sample(self) -> bool:
        """Write the farm's totals now, unless a sample younger than period_s is there."""
        return bool(self._sample(keys=[K_HISTORY, K_STATS],
                                 args=[round(self.period_s * 1000), self.maxlen]))  # fmt: skip

    def since(self, since_s: float) -> dict:
        """{"now": the totals now, "samples": those of the last since_s seconds, oldest first},
        each {"t": Unix time in seconds by Redis's clock, "tiles_done", "rays"}."""
        now_ms, tiles, rays, rows = self._read(keys=[K_HISTORY, K_STATS],
                                               args=[round(since_s * 1000)])  # fmt: skip
        samples = []
        for entry, fields in rows:
            f = {_s(k): v for k, v in zip(fields[0::2], fields[1::2], strict=True)}
            samples.append(_sample(int(_s(entry).split("-")[0]), f["tiles_done"], f["rays"]))
        return {"now": _sample(int(now_ms), tiles, rays), "samples": samples}
