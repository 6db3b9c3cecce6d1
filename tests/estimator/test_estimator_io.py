"""estimator.io without the CLI: a drive read from an .npz, walked in chunks, its refusals as InputError.

The messages themselves are pinned through ``roadahead process`` (tests/e2e/test_cli.py).
"""

from __future__ import annotations

import numpy as np
import pytest

from estimator.io import InputError, read_npz_drive

N = 70_000  # samples: members large enough to be memory-mapped (estimator.npz_io.MAP_MIN_BYTES)


def _drive(path, **change):
    rng = np.random.default_rng(3)
    arrays = {"sample_rate_hz": np.float64(500.0), "sprung_accel_mps2": rng.normal(size=N),
              "deflection_m": rng.normal(size=N) * 1e-2, "speed_mps": np.full(N, 20.0),
              "damper_current_a": np.full(N, 0.8)}
    arrays.update(change)
    np.savez(path, **arrays)
    return arrays


def test_npz_drive_is_mapped_and_its_chunks_are_the_arrays(tmp_path):
    want = _drive(tmp_path / "d.npz")
    drive = read_npz_drive(tmp_path / "d.npz")
    assert drive.fmt == "npz" and drive.sample_rate_hz == 500.0 and drive.n_samples == N
    assert isinstance(drive.deflection_m, np.memmap) and not drive.values_checked
    got: dict[str, list] = {}
    stops = []
    for sl, chunk in drive.chunks(30_000):
        stops.append(sl.stop)
        assert sorted(chunk) == ["damper_current_a", "deflection_m", "speed_mps", "sprung_accel_mps2"]
        for name, x in chunk.items():
            got.setdefault(name, []).append(x)
    assert stops == [30_000, 60_000, N]
    for name, parts in got.items():
        assert np.array_equal(np.concatenate(parts), want[name])


def test_npz_values_are_checked_as_the_drive_is_walked(tmp_path):
    bad = np.full(N, 0.8)
    bad[65_000] = np.inf
    _drive(tmp_path / "d.npz", damper_current_a=bad)
    drive = read_npz_drive(tmp_path / "d.npz")  # the shapes are fine: refused only when the chunk comes
    chunks = drive.chunks(30_000)
    next(chunks), next(chunks)
    with pytest.raises(InputError, match=r"damper_current_a must be finite, damper_current_a\[65000\] = inf"):
        next(chunks)


def test_input_error_is_a_value_error_naming_the_file(tmp_path):
    with pytest.raises(ValueError, match=r"^input .*missing\.npz does not exist$"):
        read_npz_drive(tmp_path / "missing.npz")
