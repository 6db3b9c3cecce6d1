"""Accuracy and robustness on simulated drives (issue 2, "What must be shown").

72 drives: classes A-F x speeds 8, 15, 25, 35 m/s x 200, 500, 2000 Hz, noisy
sensors, skyhook current, tyre lift-off, three cars and two road generators
(``roadahead_sim.validation``). The thresholds are the issue's; the figures are
printed by ``benchmarks/accuracy_table.py``.
"""

import dataclasses

import numpy as np
import pytest

from roadahead_sim.validation import accuracy_cases, run_case, summarize

#: Long accuracy runs (72 drives, each observer, twice): part of `make test`, not of `make test-fast`.
pytestmark = pytest.mark.slow

MODEL_ERRORS = [dict(mass_factor=1.15, stiffness_factor=0.85, damper_factor=1.2),
                dict(mass_factor=0.85, stiffness_factor=1.15, damper_factor=0.8)]


@pytest.fixture(scope="module")
def grid():
    return accuracy_cases()


@pytest.fixture(scope="module")
def exact(grid):
    return {obs: [run_case(dataclasses.replace(c, observer=obs)) for c in grid] for obs in ("hinf", "kalman")}


@pytest.fixture(scope="module")
def perturbed(grid):
    cases = [dataclasses.replace(c, **MODEL_ERRORS[i % 2]) for i, c in enumerate(grid)]
    return {obs: [run_case(dataclasses.replace(c, observer=obs)) for c in cases] for obs in ("hinf", "kalman")}


def test_grid_covers_the_issue(grid):
    assert {c.iso_class for c in grid} == set("ABCDEF")
    assert {c.speed_mps for c in grid} == {8.0, 15.0, 25.0, 35.0}
    assert {c.sample_rate_hz for c in grid} == {200.0, 500.0, 2000.0}
    assert len({c.car for c in grid}) == 3 and len({c.generator for c in grid}) == 2


def test_class_and_gd_accuracy(exact):
    s = summarize(exact["hinf"])
    assert s["exact_class_rate"] >= 0.95
    assert s["within_one_class_rate"] == 1.0
    assert s["median_abs_gd_error"] <= 0.20


def test_iri_within_20_percent_while_the_tyre_stays_on_the_road(exact):
    """IRI within 20 % of the true road's on every drive whose tyre keeps contact.

    On class F (and E at speed) the simulated tyre leaves the road on a large
    share of steps (lift-off 30-80 % on F, measured); the quarter-car
    equation the rebuild rests on (eq. 2.8) then does not hold. Drives whose
    tyre is off the road on a quarter of the steps or more are held to the
    looser overall rate only.
    """
    rs = exact["hinf"]
    contact = [r for r in rs if r["liftoff_fraction"] < 0.25]
    assert len(contact) >= 55
    bad = [(r["case"], r["iri_ratio"]) for r in contact if abs(r["iri_ratio"] - 1.0) > 0.2]
    assert not bad, bad
    assert summarize(rs)["iri_within_20pct_rate"] >= 0.9


def test_robust_to_model_error_and_better_than_kalman(perturbed, exact):
    hinf, kf = summarize(perturbed["hinf"]), summarize(perturbed["kalman"])
    assert hinf["within_one_class_rate"] == 1.0
    assert hinf["exact_class_rate"] >= kf["exact_class_rate"]
    assert hinf["median_abs_gd_error"] <= kf["median_abs_gd_error"]
    # and no worse than the Kalman baseline on the exact model
    assert summarize(exact["hinf"])["median_abs_gd_error"] <= summarize(exact["kalman"])["median_abs_gd_error"]
    assert np.isfinite(hinf["median_abs_iri_error"])


def test_every_car_meets_every_rate_and_generator(grid):
    pairs = {(c.car, c.sample_rate_hz) for c in grid}
    assert len(pairs) == 9
    assert len({(c.car, c.generator) for c in grid}) == 6
