"""Vehicle model and damper map: the v1 contract's table, bilinear and clamped, with named errors."""

import numpy as np
import pytest

from estimator.vehicle import THESIS_QUARTER_CAR, DamperMap, QuarterCar, VehicleModel, VehicleModelError


def _map():
    return DamperMap([-1.0, 0.0, 1.0], [0.5, 1.5], [[-800.0, 0.0, 600.0], [-2400.0, 0.0, 1800.0]])


def test_bilinear_between_grid_points():
    m = _map()
    # halfway in velocity at the low current: 300 N; halfway in current at v = 1: 1200 N
    assert m.force_n(0.5, 0.5) == pytest.approx(300.0)
    assert m.force_n(1.0, 1.0) == pytest.approx(1200.0)
    # both halfway: mean of 300 and 900
    assert m.force_n(0.5, 1.0) == pytest.approx(600.0)


def test_clamped_outside_the_grid_and_sign_of_velocity():
    m = _map()
    assert m.force_n(3.0, 5.0) == pytest.approx(1800.0)  # both clamped high
    assert m.force_n(-3.0, 0.0) == pytest.approx(-800.0)  # both clamped low
    v = np.linspace(-2, 2, 41)
    f = m.force_n(v, np.full_like(v, 1.0))
    assert np.all(f * v >= 0.0)  # resists: same sign as the velocity


def test_vectorised_matches_scalar():
    m = THESIS_QUARTER_CAR.damper
    rng = np.random.default_rng(0)
    v = rng.uniform(-2, 2, 200)
    c = rng.uniform(0, 2, 200)
    vec = m.force_n(v, c)
    assert np.allclose(vec, [float(m.force_n(a, b)) for a, b in zip(v, c, strict=False)])


@pytest.mark.parametrize("kwargs, message", [
    (dict(velocity_mps=[0.0, -1.0, 1.0]), "strictly ascending"),
    (dict(current_a=[1.5, 0.5]), "strictly ascending"),
    (dict(force_n=[[0.0, 0.0, 0.0]]), "one row per current"),
    (dict(force_n=[[800.0, 0.0, 600.0], [-2400.0, 0.0, 1800.0]]), "sign of the velocity"),
    (dict(force_n=[[-800.0, 0.0, float("nan")], [-2400.0, 0.0, 1800.0]]), "finite"),
])
def test_damper_map_errors_are_named(kwargs, message):
    base = dict(velocity_mps=[-1.0, 0.0, 1.0], current_a=[0.5, 1.5],
                force_n=[[-800.0, 0.0, 600.0], [-2400.0, 0.0, 1800.0]])
    base.update(kwargs)
    with pytest.raises(VehicleModelError, match=message):
        DamperMap(**base)


def test_vehicle_model_from_contract_body_and_rear_defaults_to_front():
    body = {"name": "sedan", "axles": {"front": THESIS_QUARTER_CAR.to_dict()}}
    vm = VehicleModel.from_dict(body)
    assert vm.rear == vm.front
    assert vm.axle("rear").sprung_mass_kg == pytest.approx(608.7)
    assert VehicleModel.from_dict(vm.to_dict()).to_dict() == vm.to_dict()


@pytest.mark.parametrize("mutate, message", [
    (lambda a: a.update(sprung_mass_kg=-1), "axles.front: sprung_mass_kg must be positive"),
    (lambda a: a.update(unsprung_mass_kg=0), "unsprung_mass_kg must be positive"),
    (lambda a: a.pop("tire_stiffness_n_per_m"), "missing tire_stiffness_n_per_m"),
    (lambda a: a["damper"].pop("force_n"), "damper.force_n is missing"),
])
def test_vehicle_model_errors_name_the_field(mutate, message):
    axle = THESIS_QUARTER_CAR.to_dict()
    mutate(axle)
    with pytest.raises(VehicleModelError, match=message):
        VehicleModel.from_dict({"name": "x", "axles": {"front": axle}})


def test_unknown_axle_and_missing_name():
    with pytest.raises(VehicleModelError, match="unknown axle"):
        VehicleModel.from_dict({"name": "x", "axles": {"front": THESIS_QUARTER_CAR.to_dict(), "middle": {}}})
    with pytest.raises(VehicleModelError, match="name"):
        VehicleModel.from_dict({"axles": {"front": THESIS_QUARTER_CAR.to_dict()}})


def test_thesis_car_frequencies():
    # Table 2.1 of the thesis: body ~1.3 Hz, wheel hop ~12.6 Hz (thesis 3.1 quotes 12 Hz)
    assert THESIS_QUARTER_CAR.body_frequency_hz() == pytest.approx(1.28, abs=0.02)
    assert THESIS_QUARTER_CAR.wheel_hop_frequency_hz() == pytest.approx(12.6, abs=0.1)
    assert isinstance(THESIS_QUARTER_CAR, QuarterCar)
