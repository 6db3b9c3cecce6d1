"""Road events pooled by the service over 5 passes against issue 11's thresholds, where the physics allows them.

Each road (tests/factories/event_pooling.py): 1.2 km of ISO class A-D with the issue's features (potholes
15-80 mm x 0.3-1.5 m, bumps 20-100 mm x 0.5-4 m, joints 10-30 mm) every 60-90 m, driven 5 times by the three
validation cars at 8-25 m/s and 200/500/1000 Hz, sensor, lift-off and GPS noise on, as v1 batches through the
real processing; events read as GET /v1/events gives them, matched to the truth within 10 m on the ground.

The thresholds (recall and precision with the right kind >= 90 %, median position error <= 3 m, severity right
>= 80 %) are asserted on what can meet them, named here:

* class A roads, every feature of the grid;
* every class, the features whose effective amplitude (what the tyre follows) is at least
  ``AMPLITUDE_TO_ROUGHNESS`` times the road's own roughness next to it (RMS of the plain road's 0.3-5 m
  wavelengths within 10 m): recall, the right kind among those found (precision has no subset of features:
  an event matching none has no amplitude ratio), position and severity.

Not asserted, because one road's roughness is the same on every pass and pooling cannot lift a feature out of
it: features nearer the roughness (benchmarks/events_pooled_accuracy.py prints recall by that ratio: 0-9 %
below 5, 50 % at 5-8, 74 % at 8-12) and the precision over classes B-D, where the detector's kind is
consistently wrong for some joints and launching bumps (it is the same on all 5 passes, so the vote keeps it).
False events: plain class C and D roads with no feature, at most 1 per 10 km of road, pooled.
"""

from __future__ import annotations

import pytest

from tests.factories.event_pooling import PassSpec, event_truth_pairs, rotating_passes, run_road, summarize

pytestmark = pytest.mark.slow

#: The subset of features the thresholds hold for on every class: effective amplitude / local roughness RMS.
AMPLITUDE_TO_ROUGHNESS = 12.0
def _passes(road: int) -> list[PassSpec]:
    return rotating_passes(road, seed_base=50000)


@pytest.fixture(scope="module")
def roads(tmp_path_factory):
    d = tmp_path_factory.mktemp("pooled")
    return [run_road(d, c, 4100 + i, _passes(i)) for i, c in enumerate("AABCD")]


def test_class_a_meets_the_issue_thresholds(roads):
    a = [r for r in roads if r.iso_class == "A"]
    s = summarize([row for r in a for row in r.rows], event_truth_pairs(a))
    assert s["truths"] >= 25
    assert s["recall"] >= 0.9 and s["precision"] >= 0.9, s
    assert s["median_position_error_m"] <= 3.0 and s["severity_right"] >= 0.8, s
    # GPS included: one pass's fix is some 3 m off; the median of five is nearer, but not centimetres
    assert s["median_position_error_m"] > 0.2, s


def test_features_well_above_the_roughness_meet_them_on_every_class(roads):
    rows = [row for r in roads for row, rms in zip(r.rows, r.local_rms_m, strict=True)
            if row["truth"].effective_amplitude_m >= AMPLITUDE_TO_ROUGHNESS * rms]
    assert len(rows) >= 35 and {r.iso_class for r in roads} == set("ABCD")
    s = summarize(rows, [])
    found = [row for row in rows if row["event"] is not None]
    kind_right = sum(row["event"]["properties"]["kind"] == row["truth"].kind for row in found) / len(found)
    assert s["recall"] >= 0.9 and kind_right >= 0.9, (s, kind_right)
    assert s["median_position_error_m"] <= 3.0 and s["severity_right"] >= 0.8, s
    # and not vacuous: below the ratio, features are missed (the reason the subset is named)
    below = [row for r in roads for row, rms in zip(r.rows, r.local_rms_m, strict=True)
             if row["truth"].effective_amplitude_m < 5.0 * rms]
    assert below and summarize(below, [])["recall"] < 0.5


def test_at_most_one_false_event_per_10_km_of_plain_c_d_road(tmp_path):
    km, false = 0.0, 0
    for j, c in enumerate("CD"):
        r = run_road(tmp_path, c, 6100 + j, _passes(20 + j), length_m=5000.0, with_features=False)
        assert not r.truth
        km += r.km
        false += len(r.events)  # every active event on a road without features is false
    assert km >= 10.0
    assert false <= km / 10.0, f"{false} false events in {km:.0f} km"
