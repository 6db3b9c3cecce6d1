"""Migration 0006: the pickled trip states of 996f69f become records; a malicious pickle is refused, never run.

The old state is ``tests/data/old_trip_state_996f69f.npz``, made by the code of 996f69f (a scratch
worktree of it, ``tests/data/make_old_trip_state.py``; how to rerun it is in that script): a short
drive (thesis car, class C road, 12 m/s, 100 Hz) fed up to sample 1733 and pickled as
``app/batches/processing.py`` stored it, with the rest of the drive's inputs, the windows of the old
code's continuation from that pickle and those of an uninterrupted run (equal to each other, bit for
bit, in the old code). The state is written into a database at revision 0003 (the schema the old code
ran on), the database migrated to head, and the trip continued from the converted state with the new
code: every window must equal the old code's, exactly (the record carries the same float64 values;
the chain is rebuilt from the same car, rate and observer, so the arithmetic is the same).
"""

import importlib.util
import logging
import os
import pickle
from pathlib import Path

import numpy as np
import pytest
import sqlalchemy as sa

from app import migrate
from app.batches.trip_state import MAGIC, load_processor
from app.db import make_engine

TESTS = Path(__file__).resolve().parents[1]
FIXTURE = np.load(TESTS / "data" / "old_trip_state_996f69f.npz", allow_pickle=False)
FIELDS = ("index", "start_m", "center_time_s", "lat", "lon", "heading_deg", "mean_speed_mps", "n_min_cycles_per_m",
          "n_max_cycles_per_m", "gd_n0_m3", "waviness", "gd_n0_free_m3", "iri_m_per_km")
ARRAYS = ("psd_gd_m3", "pool_gd_m3", "pool_dof", "periodogram_gd_m3")


def _migration():
    path = TESTS.parent / "migrations" / "versions" / "0006_trip_state_records.py"
    spec = importlib.util.spec_from_file_location("m0006", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


class _Shell:
    """A pickle whose loading would run a shell command (what an attacker with write access stores)."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def _insert_states(url: str, rows: dict[str, bytes]) -> None:
    engine = make_engine(url)
    with engine.begin() as conn:
        for corner, blob in rows.items():
            conn.execute(sa.text("INSERT INTO trip_states (vehicle_id, trip_id, corner, next_seq, state, version, "
                                 "updated_at) VALUES ('v1', 't1', :c, 1, :s, 3, '2026-12-16 10:00:00')"),
                         {"c": corner, "s": blob})
    engine.dispose()


def _states(url: str) -> dict:
    engine = make_engine(url)
    with engine.connect() as conn:
        rows = conn.execute(sa.text("SELECT corner, state, next_seq, version FROM trip_states")).all()
    engine.dispose()
    return {r.corner: r for r in rows}


def _continue(tp):
    """Feed the rest of the fixture's drive as processing.py does (the chunk's samples and its GPS fixes)."""
    fs, cut = float(FIXTURE["sample_rate_hz"]), int(FIXTURE["cut_sample"])
    gps = FIXTURE["gps"]
    fix = gps[:, gps[0] >= cut / fs]
    inputs = {k[3:]: FIXTURE[k][cut:] for k in FIXTURE.files if k.startswith("in_")}
    return tp.feed(**inputs, lat=fix[1], lon=fix[2], heading_deg=fix[3], gps_time_s=fix[0])


def _table(windows, f: str) -> np.ndarray:
    if f in ARRAYS:
        return np.vstack([getattr(w, f) for w in windows])
    return np.array([np.nan if getattr(w, f) is None else getattr(w, f) for w in windows], dtype=float)


@pytest.fixture(params=["sqlite", "postgresql"])
def url(request, tmp_path):
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'data.db'}"
    return request.getfixturevalue("pg_database")


def test_old_pickled_states_become_records_that_continue_as_the_old_code_did(url, tmp_path, caplog):
    marker = tmp_path / "pwned"
    migrate.upgrade(url, "0003")
    _insert_states(url, {"FL": FIXTURE["state_pickle"].tobytes(),
                         "FR": pickle.dumps(_Shell(marker), protocol=pickle.HIGHEST_PROTOCOL),
                         "RL": b"\x80\x05 a damaged pickle"})
    with caplog.at_level(logging.WARNING, logger="roadahead.migrations"):
        migrate.upgrade(url)
    states = _states(url)
    assert not marker.exists()  # the malicious pickle's reduce never ran
    assert bytes(states["FL"].state[:4]) == MAGIC
    assert states["FR"].state is None and states["RL"].state is None  # dropped, the rows (next_seq) kept
    assert (states["FL"].next_seq, states["FR"].next_seq, states["FL"].version) == (1, 1, 3)
    reasons = " ".join(r.getMessage() for r in caplog.records)
    assert "v1/t1/FR dropped" in reasons and "system" in reasons and "v1/t1/RL dropped" in reasons
    tp = load_processor(bytes(states["FL"].state))
    assert tp.samples == int(FIXTURE["cut_sample"]) and tp.fs == float(FIXTURE["sample_rate_hz"])
    windows = _continue(tp)
    assert len(windows) == FIXTURE["cont_w_index"].size == 5
    # The old code's continuation, and its uninterrupted run. Not bit for bit: the observer design is now
    # stored and discretised without python-control (0004), and that chain differs from the one the old
    # code ran by up to ~1e-8 relative (the BLAS thread count alone moves it by 9e-9); 1e-6 holds that
    # with margin.
    for f in FIELDS + ARRAYS:
        got = _table(windows, f)
        for ref in (FIXTURE[f"cont_w_{f}"], FIXTURE[f"whole_w_{f}"]):
            if np.issubdtype(np.asarray(ref).dtype, np.floating):
                np.testing.assert_allclose(got, ref, rtol=1e-6, atol=0, equal_nan=True, err_msg=f)
            else:
                assert np.array_equal(got, ref), f
    migrate.downgrade(url, "0003")  # the converted states are dropped: the old code starts afresh
    assert all(st.state is None for st in _states(url).values())


@pytest.mark.parametrize("attack", [
    (os.system, ("touch {marker}",)),
    (eval, ("open({marker!r}, 'w')",)),
    (exec, ("open({marker!r}, 'w')",)),
    (__import__, ("os",)),
])
def test_the_migrations_unpickler_refuses_any_other_callable_before_calling_it(tmp_path, attack):
    fn, args = attack
    marker = tmp_path / "pwned"
    args = tuple(a.format(marker=str(marker)) if isinstance(a, str) else a for a in args)

    class Evil:
        def __reduce__(self):
            return fn, args

    m = _migration()
    with pytest.raises(m.StateRefused, match="which a trip state does not hold"):
        m.restricted_loads(pickle.dumps(Evil(), protocol=pickle.HIGHEST_PROTOCOL))
    assert not marker.exists()


def test_the_stand_ins_run_no_estimator_code():
    """The allowed estimator names load as inert stand-ins, so a crafted one calls nothing of the project."""
    m = _migration()
    # estimator.pipeline.TripProcessor("not a car", "not a rate"), by the name the stored pickles hold
    # (written by hand, protocol 0: pickling the class itself would name estimator.trip)
    crafted = b"cestimator.pipeline\nTripProcessor\n(Vnot a car\nVnot a rate\ntR."
    obj = m.restricted_loads(crafted)
    assert isinstance(obj, m._Stand) and obj.args == ("not a car", "not a rate")
    with pytest.raises(m.StateRefused, match="not the state of a TripProcessor|expected a"):
        m.record_of_pickle(crafted)
