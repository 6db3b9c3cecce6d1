"""``roadahead demo`` ends with how its batches ended, and exits non-zero when any failed; it lists the road
events found next to the features placed on its route (a real run of the demo on a short route)."""

from __future__ import annotations

import math
import re

import pytest
from typer.testing import CliRunner

from app.cli import app
from app.cli.demo_events import FoundEvent, PlacedTruth, ground_distance_m, match_events
from app.cli.service_commands import summarize_batches
from app.segments.layout import EARTH_RADIUS_M
from tests.factories.processes import free_port


def test_the_summary_counts_and_gives_the_reasons():
    s = summarize_batches([{"status": "done"}, {"status": "done"},
                           {"status": "failed", "error": "transient failure (observer synthesis timed out), gave up"},
                           {"status": "failed", "error": "transient failure (observer synthesis timed out), gave up"},
                           {"status": "failed", "error": "ValueError: bad"},
                           {"status": "queued", "last_error": "SynthesisError: did not finish within 30 s"}])
    assert not s.ok and s.total == 6 and s.by_status == {"done": 2, "failed": 3, "unfinished": 1}
    assert s.reasons[0] == ("failed: transient failure (observer synthesis timed out), gave up", 2)
    text = s.text()
    assert "6 (2 done, 3 failed, 1 unfinished)" in text and "ValueError: bad" in text
    assert "unfinished: SynthesisError" in text
    assert summarize_batches([{"status": "done"}]).ok


def test_a_demo_whose_batches_fail_says_why_and_exits_non_zero(tmp_path, monkeypatch):
    from estimator.trip import TripProcessor
    from roadahead_sim import fleet

    real_fleet = fleet.simulate_fleet
    monkeypatch.setattr(fleet, "simulate_fleet",
                        lambda **kw: real_fleet(**{**kw, "sections": (("C", 250.0),), "features": ()}))

    def poisoned(self, *_args, **_kwargs):  # before the observer synthesis: the test spends no CPU on it
        raise ValueError("a poisoned demo batch")

    monkeypatch.setattr(TripProcessor, "__init__", poisoned)
    monkeypatch.setenv("ROADAHEAD_EMBEDDED_WORKER", "thread")  # the patch reaches this process's worker only
    monkeypatch.delenv("ROADAHEAD_ADMIN_TOKEN", raising=False)
    r = CliRunner().invoke(app, ["demo", "--exit", "--passes", "1", "--port", str(free_port()),
                                 "--database", str(tmp_path / "demo.db")])
    assert r.exit_code == 1, r.output
    assert "0 segments" in r.output
    assert "failed: ValueError: a poisoned demo batch" in r.output and " failed)" in r.output


def _north_deg(m: float) -> float:
    """Latitude of a point ``m`` due north of (57.7, 12.0), on the sphere the summary measures on."""
    return 57.7 + math.degrees(m / EARTH_RADIUS_M)


def _placed(kind: str, center_m: float, amplitude_m: float) -> PlacedTruth:
    return PlacedTruth(kind, center_m, amplitude_m, _north_deg(center_m), 12.0)


def _found(event_id: str, kind: str, at_m: float, amplitude_m: float = 0.05) -> FoundEvent:
    return FoundEvent(event_id, kind, "medium", amplitude_m, _north_deg(at_m), 12.0, 2, 3)


def test_matching_is_one_to_one_nearest_first_and_lists_the_rest():
    placed = [_placed("bump", 300.0, 0.06), _placed("pothole", 100.0, 0.05), _placed("joint", 500.0, 0.03)]
    # e2 lies 2 m from the bump, e1 4 m: the bump takes e2, e1 is left over; e3 is 12 m off (too far); e4 alone
    found = [_found("e1", "bump", 304.0), _found("e2", "bump", 298.0), _found("e3", "joint", 512.0),
             _found("e4", "pothole", 101.0), _found("e5", "bump", 900.0)]
    s = match_events(placed, found, (57.7, 12.0))
    assert [m.placed.center_m for m in s.matches] == [100.0, 300.0, 500.0]
    assert [m.found.event_id if m.found else None for m in s.matches] == ["e4", "e2", None]
    assert s.matches[0].distance_m == pytest.approx(1.0, abs=0.01)
    assert s.matches[1].distance_m == pytest.approx(2.0, abs=0.01)
    assert [(e.event_id, round(at_m)) for e, at_m in s.extra] == [("e1", 304), ("e3", 512), ("e5", 900)]
    assert s.found == 2 and all(m.kind_right for m in s.matches[:2])
    text = s.text()
    assert "3 placed, 2 found (2 of the right kind), 3 extra" in text
    assert re.search(r"joint +at +500 m, +30 mm \(medium\): not found", text), text
    assert re.search(r"bump +at +300 m, +60 mm \(high\): bump medium 50 mm .*, 2\.0 m away", text), text
    assert re.search(r"extra +at +900 m: bump medium 50 mm", text), text
    assert ground_distance_m(57.7, 12.0, 57.7, 12.0) == 0.0


#: A short route for a real demo run: a class A stretch with one feature of each kind (the detector's best
#: conditions, docs/events.md), none in the trip's last 100 m (the drive ends 30 m before the road's end).
SHORT_SECTIONS = (("A", 520.0),)


def test_the_demo_lists_the_events_found_next_to_the_features_placed(tmp_path, monkeypatch):
    from roadahead_sim import fleet
    from roadahead_sim.features import Feature

    features = (Feature("pothole", 120.0, 0.05, 0.8), Feature("bump", 230.0, 0.06, 3.0),
                Feature("joint", 340.0, 0.03))
    real_fleet = fleet.simulate_fleet
    monkeypatch.setattr(fleet, "simulate_fleet", lambda **kw: real_fleet(
        **{**kw, "sections": SHORT_SECTIONS, "features": features, "seed": 5}))
    monkeypatch.delenv("ROADAHEAD_ADMIN_TOKEN", raising=False)
    r = CliRunner().invoke(app, ["demo", "--exit", "--passes", "1", "--port", str(free_port()),
                                 "--database", str(tmp_path / "demo.db")])
    assert r.exit_code == 0, r.output
    head = re.search(r"road events: (\d+) placed, (\d+) found \((\d+) of the right kind\), (\d+) extra", r.output)
    assert head, r.output
    placed, found, right, extra = map(int, head.groups())
    assert placed == 3
    # three cars over a class A road (measured: each feature detected by all 3 passes, 0.8-1.7 m off, no extra)
    for kind, center_m in (("pothole", 120.0), ("bump", 230.0), ("joint", 340.0)):
        m = re.search(rf"  {kind} +at +{center_m:.0f} m, [^\n]*: {kind} (low|medium|high) (\d+) mm "
                      rf"\(detected by (\d) of (\d) passes\), ([\d.]+) m away", r.output)
        assert m, (kind, r.output)
        assert float(m.group(5)) <= 5.0 and int(m.group(3)) >= 2, m.group(0)
    assert (found, right, extra) == (3, 3, 0), r.output
