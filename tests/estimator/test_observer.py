"""Observers and the chain, proven by simulation: drive a model over a known road, get the road back."""

import json
import subprocess
import sys

import control
import numpy as np
import pytest
from scipy import signal

from estimator.chain import build_chain, chain_for, chain_from_design, clear_chain_cache
from estimator.observer import (
    ObserverDesign,
    ObserverWeights,
    SynthesisError,
    hinf_observer,
    quarter_car_plant,
    synthesis_count,
)
from estimator.trip import TripProcessor
from estimator.vehicle import THESIS_QUARTER_CAR as CAR
from roadahead_sim.drive import simulate_drive
from roadahead_sim.roads import iso8608_road


def test_hinf_synthesis_reports_gamma_and_is_stable():
    d = hinf_observer(CAR)
    assert np.isfinite(d.gamma) and d.gamma > 0
    assert np.all(np.real(np.linalg.eigvals(np.asarray(d.system.A))) < 0)
    assert d.synthesis_seconds > 0


def test_observer_recovers_linear_plant_states():
    """Linear plant, exact outputs, known force remainder: the velocities come back (method.md: sign of K)."""
    d = hinf_observer(CAR)
    g = quarter_car_plant(CAR, d.b0_n_s_per_m)
    fs = 1000.0
    t = np.arange(0, 30, 1 / fs)
    rng = np.random.default_rng(0)
    # band-limited road (0.3-30 Hz) and a force remainder
    sos = signal.butter(2, [0.3, 30], btype="band", fs=fs, output="sos")
    zr = signal.sosfilt(sos, rng.standard_normal(t.size)) * 0.01
    u_f = 200 * np.sin(2 * np.pi * 1.3 * t)
    y = control.forced_response(g, t, np.vstack([u_f, zr])).outputs
    est = control.forced_response(d.system, t, np.vstack([y[0], y[1], y[2], u_f])).outputs
    k = int(5 * fs)
    rel = np.std(est[:, k:] - y[3:, k:], axis=1) / np.std(y[3:, k:], axis=1)
    assert rel[1] < 0.05  # sprung velocity
    assert rel[3] < 0.15  # unsprung velocity, the input of the rebuild (measured 0.116)


def test_synthesis_failure_has_a_reason_and_is_bounded():
    # A zero road level makes the problem degenerate: it must fail (or time out) with a reason.
    # (the bound itself: tests/estimator/test_synthesis_child.py::test_timeout_is_a_synthesis_timeout, no clock read)
    bad = ObserverWeights(road_gd_n0_m3=0.0, noise_accel_mps2=0.0)
    with pytest.raises(SynthesisError):
        hinf_observer(CAR, bad, timeout_s=3.0)


def test_sos_chain_equals_state_space_chain():
    ch = build_chain(CAR, 500.0)
    disc = control.c2d(ch.continuous, 1 / 500.0, method="tustin")
    f = np.geomspace(0.1, 200, 50)
    h_ss = np.asarray(control.frequency_response(disc, 2 * np.pi * f).complex).reshape(4, -1)
    _, h_out = signal.sosfreqz(ch.output_sos, worN=2 * np.pi * f / 500.0)  # the anti-alias low-pass
    h_ss = h_ss * h_out
    # both in float64; measured 1.8e-5, on the force path at 0.12 Hz where its gain is 2.5e-6 (elsewhere < 1e-9)
    assert np.max(np.abs(ch._chain_response(f) - h_ss) / np.abs(h_ss)) < 5e-5


def test_frequency_response_is_the_loop_of_solves_bit_for_bit():
    """The stacked solve of ``chain._frequency_response`` against one solve per frequency (26fa6f9's)."""
    from estimator.chain import _frequency_response
    from estimator.observer import quarter_car_matrices

    ch = chain_for(CAR, 500.0)
    a, b, c, d = quarter_car_matrices(CAR, ch.design.b0_n_s_per_m)
    w = 2 * np.pi * np.geomspace(1e-6, 250.0, 1200)
    for sys_c in ((a, b[:, 1:2], c[0:3], d[0:3, 1:2]), (a, b, c, d), ch.continuous_abcd, ch.velocity_continuous_abcd):
        eye = np.eye(sys_c[0].shape[0])
        loop = np.stack([sys_c[2] @ np.linalg.solve(1j * x * eye - sys_c[0], sys_c[1]) + sys_c[3] for x in w], axis=-1)
        assert np.array_equal(_frequency_response(sys_c, w), loop)


@pytest.mark.parametrize("fs", [200.0, 500.0, 2000.0])
def test_road_gain_is_near_unity_in_the_band(fs):
    ch = chain_for(CAR, fs)
    h = np.abs(ch.road_gain(np.geomspace(0.5, 25, 30)))
    assert h.min() > 0.6 and h.max() < 2.0


def test_chain_rebuilds_the_simulated_road_spectrum():
    """Nonlinear, noisy simulation: the rebuilt road's PSD over the true one equals the predicted |H|^2."""
    fs = 500.0
    rng = np.random.default_rng(3)
    road = iso8608_road("C", length_m=1400, rng=rng)
    drive = simulate_drive(CAR, road, speed_mps=20.0, sample_rate_hz=fs, rng=rng, duration_s=60.0)
    ch = chain_for(CAR, fs)
    z, _, _, _ = ch.run(deflection_m=drive.deflection_m, sprung_accel_mps2=drive.sprung_accel_mps2,
                        damper_current_a=drive.damper_current_a)
    k = int(5 * fs)
    f, p_est = signal.welch(z[k:], fs, nperseg=4096)
    _, p_true = signal.welch(drive.road_elevation_at_tyre_m[k:], fs, nperseg=4096)
    pred = np.abs(ch.road_gain(f)) ** 2
    band = (f > 1.0) & (f < 25.0)
    ratio = p_est[band] / p_true[band] / pred[band]
    assert np.median(ratio) == pytest.approx(1.0, abs=0.1)
    assert np.percentile(ratio, 90) < 1.6


def test_chain_cache_hits():
    """One synthesis per car, kind and weights: a second call and a second rate reuse the design."""
    clear_chain_cache()
    n0 = synthesis_count()
    a = chain_for(CAR, 400.0)
    assert synthesis_count() == n0 + 1
    assert chain_for(CAR, 400.0) is a
    other_rate = chain_for(CAR, 250.0)
    assert other_rate is not a and other_rate.design is a.design
    assert synthesis_count() == n0 + 1
    assert chain_for(CAR, 400.0, kind="kalman") is not a


def test_given_design_is_used_and_remembered():
    """A stored design is discretised, never synthesised again, also for a later call without it."""
    design = ObserverDesign.from_dict(json.loads(json.dumps(hinf_observer(CAR).to_dict())))
    clear_chain_cache()
    n0 = synthesis_count()
    a = chain_for(CAR, 300.0, design=design)
    assert a.design is design
    assert chain_for(CAR, 300.0) is a  # e.g. a trip state unpickled later: finds the design, no synthesis
    assert chain_for(CAR, 600.0).design is design
    assert synthesis_count() == n0


def _drive_windows(chain):
    rng = np.random.default_rng(5)
    road = iso8608_road("C", length_m=700.0, rng=rng)
    d = simulate_drive(CAR, road, speed_mps=20.0, sample_rate_hz=chain.sample_rate_hz, rng=rng,
                       duration_s=30.0)
    tp = TripProcessor(CAR, chain.sample_rate_hz, chain=chain)
    step = int(10 * chain.sample_rate_hz)
    for i in range(0, d.n_samples, step):
        tp.feed(sprung_accel_mps2=d.sprung_accel_mps2[i:i + step], deflection_m=d.deflection_m[i:i + step],
                speed_mps=d.measured_speed_mps[i:i + step], damper_current_a=d.damper_current_a[i:i + step])
    return tp.finish()


def test_chain_from_stored_design_equals_the_synthesised_one_bit_for_bit():
    """Design -> JSON -> design -> chain gives the same sections, windows and fit as the design in memory."""
    design = hinf_observer(CAR)
    stored = ObserverDesign.from_dict(json.loads(json.dumps(design.to_dict())))
    for name in ("a", "b", "c", "d"):
        assert np.array_equal(getattr(stored, name), getattr(design, name))
    live, from_store = chain_from_design(CAR, 500.0, design), chain_from_design(CAR, 500.0, stored)
    for s1, s2 in zip(live.input_sos + (live.velocity_sos,), from_store.input_sos + (from_store.velocity_sos,),
                      strict=False):
        assert np.array_equal(s1, s2)
    r1, r2 = _drive_windows(live), _drive_windows(from_store)
    assert len(r1.windows) == len(r2.windows) > 5
    for w1, w2 in zip(r1.windows, r2.windows, strict=False):
        assert w1.gd_n0_m3 == w2.gd_n0_m3 and w1.iri_m_per_km == w2.iri_m_per_km
        assert np.array_equal(w1.psd_gd_m3, w2.psd_gd_m3, equal_nan=True)
    assert r1.fit == r2.fit


def _old_path_sections(car, fs, design):
    """The sections as 996f69f built them, with python-control: its interconnection, c2d, minreal, zeros."""
    from estimator.chain import _derivative_cutoff_hz

    def deriv(cutoff_hz):
        wc = 2 * np.pi * cutoff_hz
        return control.ss(control.tf([wc**2, 0.0], [1.0, np.sqrt(2.0) * wc, wc**2]))

    def static(m):
        m = np.atleast_2d(m)
        return control.ss(np.zeros((0, 0)), np.zeros((0, m.shape[1])), np.zeros((m.shape[0], 0)), m)

    def sos_of(sys_d):
        sys_d = control.minreal(sys_d, tol=1e-9, verbose=False) if sys_d.nstates else sys_d
        a, b, c, d = (np.asarray(x, dtype=float) for x in (sys_d.A, sys_d.B, sys_d.C, sys_d.D))
        zeros = np.asarray(control.zeros(sys_d), dtype=complex)
        zeros, poles = zeros[np.isfinite(zeros)], np.linalg.eigvals(a)
        zref = np.exp(1j * 2 * np.pi * min(10.0, fs / 10.0) / fs)
        k = (c @ np.linalg.solve(zref * np.eye(a.shape[0]) - a, b) + d)[0, 0] / (
            np.prod(zref - zeros) / np.prod(zref - poles))
        return signal.zpk2sos(zeros, poles, k.real)

    b0, cutoff = design.b0_n_s_per_m, _derivative_cutoff_hz(fs)
    ks, kt, mus = car.spring_stiffness_n_per_m, car.tire_stiffness_n_per_m, car.unsprung_mass_kg
    m = np.eye(4)
    m[3, 2] = -b0
    x_hat = design.system * static(m)
    pick = static([[0.0, 0.0, 0.0, 1.0]])
    cont = ((static([[-ks / kt, 0.0, 1.0 + ks / kt, 0.0]]) + (mus / kt) * deriv(cutoff) * pick) * x_hat
            + static([[0.0, 0.0, 0.0, -1.0 / kt]]))
    disc = control.c2d(cont, 1.0 / fs, method="tustin")
    return (tuple(sos_of(disc[0, j]) for j in range(4)),
            sos_of(control.c2d(deriv(cutoff), 1.0 / fs, method="tustin")))


def test_chain_without_control_matches_the_old_control_path():
    """Windows and fit of a short drive: the numpy/slycot discretisation against 996f69f's python-control one.

    Tolerance 1e-8 relative: the two interconnections round differently (state order, realisation of the
    differentiator), measured 1.5e-11 on the windows' Gd, 3.5e-10 on their PSD, 4.4e-12 on the drive's fit.
    """
    import dataclasses

    new = chain_for(CAR, 500.0)
    sos, vel = _old_path_sections(CAR, 500.0, new.design)
    assert [s.shape for s in sos] == [s.shape for s in new.input_sos] and vel.shape == new.velocity_sos.shape
    old = dataclasses.replace(new, input_sos=sos, velocity_sos=vel)
    r_new, r_old = _drive_windows(new), _drive_windows(old)
    assert len(r_new.windows) == len(r_old.windows) > 5
    for w_new, w_old in zip(r_new.windows, r_old.windows, strict=False):
        assert w_new.gd_n0_m3 == pytest.approx(w_old.gd_n0_m3, rel=1e-8)
        assert w_new.iri_m_per_km == pytest.approx(w_old.iri_m_per_km, rel=1e-8)
        ok = np.isfinite(w_old.psd_gd_m3)
        assert np.array_equal(ok, np.isfinite(w_new.psd_gd_m3))
        assert np.allclose(w_new.psd_gd_m3[ok], w_old.psd_gd_m3[ok], rtol=1e-8, atol=0)
    assert r_new.fit.gd_n0_m3 == pytest.approx(r_old.fit.gd_n0_m3, rel=1e-8)
    assert r_new.fit.iso_class == r_old.fit.iso_class


def test_stored_design_of_another_format_is_refused():
    data = hinf_observer(CAR).to_dict() | {"format_version": 0}
    with pytest.raises(ValueError, match="format_version must be 1, 0 was given"):
        ObserverDesign.from_dict(data)


def test_kalman_design_round_trips():
    """The baseline has no gamma; it goes through the same dict and gives the same chain."""
    ch = chain_for(CAR, 500.0, kind="kalman")
    again = chain_from_design(CAR, 500.0, ObserverDesign.from_dict(json.loads(json.dumps(ch.design.to_dict()))))
    assert ch.design.gamma is None and again.design.kind == "kalman"
    assert all(np.array_equal(a, b) for a, b in zip(ch.input_sos, again.input_sos, strict=False))


def test_processing_path_imports_neither_control_nor_matplotlib():
    """Discretising a design and running the pipeline is numpy/scipy: python-control (and matplotlib) stay out."""
    code = ("import sys, json\n"
            "import estimator.pipeline, estimator.chain\n"
            "print(json.dumps(sorted(m for m in ('control', 'matplotlib', 'slycot') if m in sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=str(__import__("pathlib").Path(__file__).resolve().parents[2]))
    assert json.loads(out.stdout) == []


def test_sample_rate_out_of_range():
    with pytest.raises(ValueError, match="sample_rate_hz must be 50-5000"):
        build_chain(CAR, 20.0)
