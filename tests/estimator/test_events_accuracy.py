"""Road-event accuracy per pass on simulated drives (roadahead_sim.event_validation): thresholds that can fail.

The simulator's shapes and tyre are its own (rigid-circle envelope, lift-off on, sensor noise on); the
figures across the whole grid are printed by benchmarks/events_accuracy.py.
"""

import pytest

from roadahead_sim.event_validation import run_pass, summarize

CASES = [("A", "thesis-sedan", 15.0, 500.0), ("A", "hatchback", 25.0, 1000.0), ("B", "suv", 8.0, 200.0),
         ("B", "thesis-sedan", 20.0, 1000.0), ("C", "hatchback", 12.0, 500.0), ("C", "suv", 18.0, 200.0)]


@pytest.fixture(scope="module")
def passes():
    return [run_pass(c, car, v, fs, seed=200 + i) for i, (c, car, v, fs) in enumerate(CASES)]


def test_per_pass_recall_precision_position_and_amplitude(passes):
    s = summarize(passes)
    assert s["truths"] >= 80  # 14-15 features a pass
    assert s["recall"] >= 0.6 and s["precision"] >= 0.8, s
    assert s["median_position_error_m"] <= 0.25 and s["median_amplitude_error"] <= 0.25, s
    smooth = summarize([p for p in passes if p["class"] in "AB"])
    assert smooth["recall"] >= 0.7 and smooth["precision"] >= 0.75, smooth
    assert summarize(passes[:1])["recall"] >= 0.85  # class A at 15 m/s: almost every feature


def test_at_most_one_false_event_per_10_km_on_plain_c_d_roads():
    km, false = 0.0, 0
    for j in range(10):  # 10 x 5 km, classes C and D, three cars, three rates, 15-25 m/s
        p = run_pass("CD"[j % 2], ("thesis-sedan", "hatchback", "suv")[j % 3], (15.0, 25.0, 20.0)[j % 3],
                     (500.0, 1000.0, 200.0)[j % 3], seed=5000 + j, length_m=5000.0, with_features=False)
        km += p["km"]
        false += len(p["events"])
    assert km >= 50.0
    assert false <= km / 10.0, f"{false} false events in {km:.0f} km"
