"""estimator.npz_io: .npz members memory-mapped where numpy.savez stored them, the same arrays as numpy.load."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest

from estimator.npz_io import MAP_MIN_BYTES, NpzError, npz_keys, read_npz_arrays

N = MAP_MIN_BYTES  # samples: every float64 member below is mapped, not read


def _arrays(rng) -> dict[str, np.ndarray]:
    return {"deflection_m": rng.normal(size=N), "speed_mps": rng.normal(size=N).astype(np.float32),
            "counts": rng.integers(-1000, 1000, size=N, dtype=np.int16), "matrix_f": np.asfortranarray(
                rng.normal(size=(N // 64, 64))), "sample_rate_hz": np.float64(500.0), "empty": np.empty(0)}


def test_stored_members_are_mapped_and_equal_numpy_load(tmp_path):
    path = tmp_path / "drive.npz"
    arrays = _arrays(np.random.default_rng(0))
    np.savez(path, **arrays)
    got = read_npz_arrays(path)
    assert set(got) == set(arrays)
    for name, want in arrays.items():
        assert got[name].dtype == want.dtype and got[name].shape == want.shape, name
        np.testing.assert_array_equal(got[name], want, err_msg=name)
    for name in ("deflection_m", "speed_mps", "matrix_f"):  # big enough to map
        assert isinstance(got[name], np.memmap), name
        assert not got[name].flags.writeable, name
    assert got["matrix_f"].flags.f_contiguous


def test_compressed_members_are_read(tmp_path):
    path = tmp_path / "drive.npz"
    arrays = _arrays(np.random.default_rng(1))
    np.savez_compressed(path, **arrays)
    got = read_npz_arrays(path)
    for name, want in arrays.items():
        assert not isinstance(got[name], np.memmap), name
        np.testing.assert_array_equal(got[name], want, err_msg=name)


def test_only_the_keys_asked_for(tmp_path):
    path = tmp_path / "drive.npz"
    np.savez(path, **_arrays(np.random.default_rng(2)))
    assert set(read_npz_arrays(path, keys=["deflection_m", "absent"])) == {"deflection_m"}
    assert sorted(npz_keys(path)) == sorted(_arrays(np.random.default_rng(2)))


def test_a_member_with_an_extra_field_in_its_local_header_is_found(tmp_path):
    """The data offset comes from the local header's own name and extra lengths (they may differ from
    the central directory's): a member written with an extra field in its local header still maps."""
    path = tmp_path / "extra.npz"
    want = np.arange(N, dtype=np.float64)
    ref = tmp_path / "ref.npy"
    np.save(ref, want)
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED) as zf:
        info = zipfile.ZipInfo("deflection_m.npy")
        info.extra = b"\xfe\xca\x04\x00abcd"  # an unknown extra block of 4 bytes, kept in the local header
        zf.writestr(info, ref.read_bytes())
    got = read_npz_arrays(path)["deflection_m"]
    assert isinstance(got, np.memmap)
    np.testing.assert_array_equal(got, want)


def test_not_a_zip_and_object_arrays_are_refused(tmp_path):
    npy = tmp_path / "single.npz"
    np.save(npy.with_suffix(".npy"), np.arange(3.0))
    npy.write_bytes(npy.with_suffix(".npy").read_bytes())  # a .npy under an .npz name
    with pytest.raises(NpzError, match="not an .npz"):
        read_npz_arrays(npy)
    obj = tmp_path / "obj.npz"
    np.savez(obj, names=np.array([{"a": 1}] * (N // 8), dtype=object))
    with pytest.raises(NpzError):
        read_npz_arrays(obj)
