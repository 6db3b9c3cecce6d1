"""Write ``tests/data/old_trip_state_996f69f.npz``: a trip state as the code of 996f69f stored it (a pickle).

Run with the OLD code on the path (the state is a pickle of that code's ``TripProcessor``)::

    git worktree add /tmp/old-996 996f69f
    cd /tmp/old-996 && PYTHONPATH=/tmp/old-996 /work/wt/state/.venv/bin/python \\
        /work/wt/state/tests/data/make_old_trip_state.py /work/wt/state/tests/data/old_trip_state_996f69f.npz

A short simulated drive (thesis quarter car, class C road, 12 m/s, 40 s at 100 Hz, GPS at 10 Hz) fed as
two chunks cut at sample 1733 (an odd place: inside a window, between GPS fixes), the way
``app/batches/processing.py`` fed and stored it: the first chunk, then ``tp.windows = []`` and
``pickle.dumps(tp, protocol=pickle.HIGHEST_PROTOCOL)``. Recorded with it (plain float arrays; the file is
read with ``allow_pickle=False``, the state stays bytes): the measured inputs, the GPS fixes, the windows
of the old code's continuation (the second chunk fed to the unpickled state) and of an uninterrupted run.
"""

from __future__ import annotations

import pickle
import subprocess
import sys

import numpy as np

from estimator.pipeline import TripProcessor
from estimator.vehicle import THESIS_QUARTER_CAR as CAR
from roadahead_sim.drive import simulate_drive
from roadahead_sim.roads import iso8608_road

FS_HZ, CUT = 100.0, 1733
#: Window fields recorded (scalars; None as NaN) and the arrays compared whole.
FIELDS = ("index", "start_m", "center_time_s", "lat", "lon", "heading_deg", "mean_speed_mps", "n_min_cycles_per_m",
          "n_max_cycles_per_m", "gd_n0_m3", "waviness", "gd_n0_free_m3", "iri_m_per_km")
ARRAYS = ("psd_gd_m3", "pool_gd_m3", "pool_dof", "periodogram_gd_m3")


def feed(tp: TripProcessor, inputs: dict, gps: np.ndarray, sl: slice):
    """One chunk as processing.py fed it: the samples ``sl`` and the GPS fixes inside its time span."""
    t0, t1 = sl.start / FS_HZ, (sl.stop - 1) / FS_HZ
    fix = gps[:, (gps[0] >= t0) & (gps[0] <= t1)]
    return tp.feed(**{k: v[sl] for k, v in inputs.items()}, lat=fix[1], lon=fix[2], heading_deg=fix[3],
                   gps_time_s=fix[0])


def windows_table(windows) -> dict:
    out = {f"w_{f}": np.array([np.nan if getattr(w, f) is None else getattr(w, f) for w in windows], dtype=float)
           for f in FIELDS}
    out.update({f"w_{a}": np.vstack([getattr(w, a) for w in windows]) for a in ARRAYS})
    return out


def main(path: str) -> None:
    rng = np.random.default_rng(996)
    road = iso8608_road("C", length_m=700.0, rng=rng)
    d = simulate_drive(CAR, road, speed_mps=12.0, sample_rate_hz=FS_HZ, rng=rng, duration_s=40.0)
    inputs = {"sprung_accel_mps2": d.sprung_accel_mps2, "deflection_m": d.deflection_m,
              "speed_mps": d.measured_speed_mps, "damper_current_a": d.damper_current_a}
    gps = np.vstack([d.gps.t_s, d.gps.lat, d.gps.lon, d.gps.heading_deg])
    n = d.n_samples
    whole = TripProcessor(CAR, FS_HZ)
    whole_w = feed(whole, inputs, gps, slice(0, CUT)) + feed(whole, inputs, gps, slice(CUT, n))
    tp = TripProcessor(CAR, FS_HZ)
    first_w = feed(tp, inputs, gps, slice(0, CUT))
    tp.windows = []  # as processing.py stored it
    blob = pickle.dumps(tp, protocol=pickle.HIGHEST_PROTOCOL)
    cont_w = feed(pickle.loads(blob), inputs, gps, slice(CUT, n))
    assert len(first_w) >= 2 and len(cont_w) >= 3, (len(first_w), len(cont_w))
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    record = {"state_pickle": np.frombuffer(blob, dtype=np.uint8), "sample_rate_hz": np.float64(FS_HZ),
              "cut_sample": np.int64(CUT), "gps": gps, "made_by_commit": np.frombuffer(commit.encode(), np.uint8)}
    record.update({f"in_{k}": v for k, v in inputs.items()})
    record.update({f"cont_{k}": v for k, v in windows_table(cont_w).items()})
    record.update({f"whole_{k}": v for k, v in windows_table(whole_w[len(first_w):]).items()})
    np.savez_compressed(path, **record)
    print(f"{path}: state {len(blob)} bytes, {len(first_w)} windows before the cut, {len(cont_w)} after; {commit}")


if __name__ == "__main__":
    main(sys.argv[1])
