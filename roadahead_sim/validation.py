"""Validation of the estimator on simulated drives: accuracy, robustness, observer comparison.

Each case drives a car (from :data:`VALIDATION_CARS`, none of them tuned
for) over a random road (two generators, :func:`roadahead_sim.roads.iso8608_road`
and :func:`roadahead_sim.roads.shaped_noise_road`) with noisy sensors, a
semi-active skyhook current and tyre lift-off (:func:`roadahead_sim.drive.simulate_model_error`), then
runs :func:`estimator.pipeline.process_drive` with the car model the
estimator is told, and compares with the truth:

- class and ``Gd(n0)`` against the generator's ``Gd(n0)`` (the class's
  geometric mean);
- IRI against ASTM E1926 on the true road under the tyre, on the same 100 m
  windows (mean over windows).

Used by ``tests/estimator/test_accuracy.py`` (thresholds) and
``benchmarks/accuracy_table.py`` (the printed tables).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from estimator import iri as iri_mod
from estimator.iso8608 import class_index
from estimator.pipeline import process_drive
from estimator.trip import ProcessingConfig
from estimator.vehicle import THESIS_QUARTER_CAR, DamperMap, QuarterCar

from .drive import simulate_model_error
from .roads import iso8608_road, shaped_noise_road

__all__ = ["VALIDATION_CARS", "Case", "run_case", "accuracy_cases", "summarize"]


def _damper(scale: float) -> DamperMap:
    d = THESIS_QUARTER_CAR.damper
    return DamperMap(d.velocity_mps, d.current_a, d.force_table_n * scale)


#: Cars of the validation: the thesis car and two unlike it (our own numbers,
#: typical of their kind: a light hatchback and a heavy SUV).
VALIDATION_CARS: dict[str, QuarterCar] = {
    "thesis-sedan": THESIS_QUARTER_CAR,
    "hatchback": QuarterCar(330.0, 38.0, 21000.0, 190000.0, _damper(0.55)),
    "suv": QuarterCar(720.0, 75.0, 62000.0, 330000.0, _damper(1.35)),
}


@dataclass(frozen=True)
class Case:
    car: str
    iso_class: str
    speed_mps: float
    sample_rate_hz: float
    seed: int
    generator: str = "iso8608"  # or "shaped"
    length_m: float = 1000.0
    mass_factor: float = 1.0
    stiffness_factor: float = 1.0
    damper_factor: float = 1.0
    observer: str = "hinf"


def run_case(case: Case, config: ProcessingConfig | None = None) -> dict:
    """Simulate one drive and estimate it; returns estimate, truth and errors."""
    rng = np.random.default_rng(case.seed)
    model = VALIDATION_CARS[case.car]
    make = iso8608_road if case.generator == "iso8608" else shaped_noise_road
    road = make(case.iso_class, length_m=case.length_m + 150.0, rng=rng)
    duration = case.length_m / case.speed_mps
    drive = simulate_model_error(
        model, road, mass_factor=case.mass_factor, stiffness_factor=case.stiffness_factor,
        damper_factor=case.damper_factor, speed_mps=case.speed_mps, sample_rate_hz=case.sample_rate_hz,
        rng=rng, duration_s=duration)
    res = process_drive(model, case.sample_rate_hz, sprung_accel_mps2=drive.sprung_accel_mps2,
                        deflection_m=drive.deflection_m, speed_mps=drive.measured_speed_mps,
                        damper_current_a=drive.damper_current_a, config=config, observer=case.observer)
    cfg = config or ProcessingConfig()
    # truth IRI: the same 100 m windows on the true road under the tyre
    x = drive.distance_m - drive.distance_m[0]
    grid = np.arange(0.0, x[-1], cfg.spacing_m)
    z = np.interp(grid, x, drive.road_elevation_at_tyre_m)
    per = int(round(cfg.window_length_m / cfg.spacing_m))
    step = int(round(cfg.window_step_m / cfg.spacing_m))
    iris = [iri_mod.iri_m_per_km(z[i:i + per], cfg.spacing_m) for i in range(0, z.size - per + 1, step)]
    true_iri = float(np.mean(iris)) if iris else float("nan")
    fit = res.fit
    out = {
        "case": case, "true_class": case.iso_class, "true_gd_n0_m3": road.gd_n0_m3,
        "true_iri_m_per_km": true_iri, "liftoff_fraction": drive.liftoff_fraction,
        "windows": len(res.windows),
    }
    if fit is None:
        out.update(est_class=None, gd_ratio=float("nan"), class_error=99, iri_ratio=float("nan"))
        return out
    out.update(
        est_class=fit.iso_class, est_gd_n0_m3=fit.gd_n0_m3, gd_ratio=fit.gd_n0_m3 / road.gd_n0_m3,
        class_error=class_index(fit.iso_class) - class_index(case.iso_class),
        waviness=res.free_fit.waviness if res.free_fit else float("nan"),
        est_iri_m_per_km=res.iri_m_per_km,
        iri_ratio=(res.iri_m_per_km / true_iri) if res.iri_m_per_km else float("nan"),
        n_min=fit.n_min_cycles_per_m, n_max=fit.n_max_cycles_per_m,
    )
    return out


def accuracy_cases(*, classes="ABCDEF", speeds=(8.0, 15.0, 25.0, 35.0), rates=(200.0, 500.0, 2000.0),
                   seed0: int = 0, **kw) -> list[Case]:
    """The accuracy grid; cars and road generators rotate over the cases."""
    cars = list(VALIDATION_CARS)
    gens = ["iso8608", "shaped"]
    cases = []
    for i, (c, v, fs) in enumerate(itertools.product(classes, speeds, rates)):
        # the car shifts by one every len(rates) cases, so that every car meets every rate
        car = cars[(i + i // len(rates)) % len(cars)]
        cases.append(Case(car=car, iso_class=c, speed_mps=v, sample_rate_hz=fs,
                          seed=seed0 + i, generator=gens[(i // len(cars)) % 2], **kw))
    return cases


def summarize(results: list[dict]) -> dict:
    """Exact-class rate, within-one rate, median |Gd error|, IRI error figures."""
    ce = np.array([r["class_error"] for r in results])
    gd = np.array([r["gd_ratio"] for r in results])
    ir = np.array([r["iri_ratio"] for r in results])
    return {
        "drives": len(results),
        "exact_class_rate": float(np.mean(ce == 0)),
        "within_one_class_rate": float(np.mean(np.abs(ce) <= 1)),
        "median_abs_gd_error": float(np.nanmedian(np.abs(gd - 1.0))),
        "max_abs_gd_error": float(np.nanmax(np.abs(gd - 1.0))),
        "median_abs_iri_error": float(np.nanmedian(np.abs(ir - 1.0))),
        "max_abs_iri_error": float(np.nanmax(np.abs(ir - 1.0))),
        "iri_within_20pct_rate": float(np.mean(np.abs(ir - 1.0) <= 0.2)),
    }
