"""The ETA and progress (service/views.py) from the cost model's fields, in closed form: one value
for the job view, the list and `rayfarm submit --wait` (which prints the API's)."""

from __future__ import annotations

import pytest

from service.remote import progress_note
from service.views import eta_seconds, later_passes, pass_fraction, progress

NOW = 1000.0


def rec(**fields) -> dict:
    base = {"status": "rendering", "tiles_total": 12, "tiles_done": 3, "started_at": NOW - 100,
            "pass_started_at": 0.0, "cost_total": 0.0, "cost_done": 0.0, "progressive": 0,
            "adaptive": 0, "pass": 1, "passes": 1, "finishing": 0, "spp": 1,
            "pass_seconds": 0.0, "pass_next": 0.0}  # fmt: skip
    return base | fields


def test_tile_counts_until_there_are_costs():
    r = rec()
    assert pass_fraction(r) == 0.25
    assert eta_seconds(r, NOW) == pytest.approx(300.0)  # 100 s for a quarter: 300 s to go
    assert progress(r, eta_seconds(r, NOW), NOW) == 0.25


def test_costs_weigh_the_tiles():
    """3 tiles of 12 done, but they were 60 % of the probed cost (the expensive ones first)."""
    r = rec(cost_total=10.0, cost_done=6.0)
    assert pass_fraction(r) == 0.6
    assert eta_seconds(r, NOW) == pytest.approx(100 / 0.6 * 0.4)
    assert progress(r, None, NOW) == 0.6


def test_fixed_spp_later_passes_are_exact():
    """spp 10: passes trace 1, 1, 2, 4, 2 samples a pixel; pass 2 of 5 is under way, half done
    by cost 50 s after it started: it takes 100 s in all, the three after it 8 times that."""
    r = rec(
        progressive=1, spp=10, passes=5, pass_started_at=NOW - 50, cost_total=4.0, cost_done=2.0
    )
    r["pass"] = 1
    assert later_passes(r) == (2 + 4 + 2) / 1
    assert eta_seconds(r, NOW) == pytest.approx(50 + 800)
    r["finishing"] = 1  # it ends after this pass
    assert later_passes(r) == 0 and eta_seconds(r, NOW) == pytest.approx(50)


def test_adaptive_later_passes():
    """Pass 1 of 4 (one sample a pixel): its committed tiles took 20 s and predict 10 s for their
    next pass (the rest of the first pass), r = 0.5, and the rounds after it are taken to cost
    as much: 0.5 x 3. In pass 2 the rounds are geometric in the measured r: 0.5 + 0.25."""
    r = rec(progressive=1, adaptive=1, passes=4, pass_seconds=20.0, pass_next=10.0)
    r["pass"] = 0
    assert later_passes(r) == pytest.approx(1.5)
    whole = 100 / 0.25
    assert eta_seconds(r, NOW) == pytest.approx(whole * 0.75 + whole * 1.5)
    eta = eta_seconds(r, NOW)
    assert progress(r, eta, NOW) == pytest.approx(100 / (100 + eta))
    r["pass"] = 1
    assert later_passes(r) == pytest.approx(0.75)
    r["pass"] = 3  # the last pass: nothing after it
    assert later_passes(r) == 0.0


def test_no_eta_before_a_tile_or_once_finished():
    assert eta_seconds(rec(tiles_done=0), NOW) is None
    assert eta_seconds(rec(started_at=None), NOW) is None
    for status in ("done", "failed", "cancelled"):
        assert eta_seconds(rec(status=status), NOW) is None
    assert progress(rec(status="done"), None, NOW) == 1.0


def test_the_cli_prints_the_apis_eta():
    job = {"tiles_done": 3, "tiles_total": 12, "progressive": True, "pass": 1, "passes": 5,
           "finishing": False, "eta_s": 41.4}  # fmt: skip
    assert progress_note(job) == "tiles 3/12, pass 2/5, 41 s left"
    assert progress_note(job | {"progressive": False, "eta_s": None}) == (
        "tiles 3/12, time left unknown"
    )
