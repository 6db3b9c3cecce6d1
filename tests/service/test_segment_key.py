"""The segment key's promises over headings (app.segments.key), checked over many cells."""

from __future__ import annotations

import h3
import numpy as np

from app.segments import key


def _cells(n: int) -> list[str]:
    gen = np.random.default_rng(4)
    return [h3.latlng_to_cell(float(la), float(lo), 10)
            for la, lo in zip(gen.uniform(-60, 70, n), gen.uniform(-180, 180, n), strict=True)]


def test_opposite_directions_never_share_a_key():
    headings = np.arange(0.0, 360.0, 1.0)
    for cell in _cells(60):
        for h in headings:
            # a pass and an opposite one, each up to 15 deg off the road (at least 150 deg apart)
            for off in (-15.0, 0.0, 15.0):
                assert key.segment_key(cell, h) != key.segment_key(cell, h + 180.0 + off)


def test_right_angle_streets_never_share_a_key():
    for cell in _cells(60):
        for h in np.arange(0.0, 360.0, 1.0):
            assert key.segment_key(cell, h) != key.segment_key(cell, h + 90.0)


def test_a_road_at_a_multiple_of_45_deg_keeps_passes_up_to_45_deg_apart_together():
    """North-south, east-west and the diagonals: 22.5 deg clear of every border, in every cell."""
    for cell in _cells(60):
        for road in np.arange(0.0, 360.0, 45.0):
            keys = {key.segment_key(cell, road + d) for d in np.linspace(-22.49, 22.49, 61)}
            assert keys == {key.segment_key(cell, road)}, (cell, road)


def test_both_offsets_occur_so_no_heading_meets_a_border_in_every_cell():
    offsets = [key.axis_offset_deg(c) for c in _cells(60)]
    assert set(offsets) == {22.5, 67.5}
    assert min(offsets.count(22.5), offsets.count(67.5)) >= 15


def test_a_pair_is_split_only_at_a_border_and_as_often_as_its_angle_over_90_deg():
    """For a road at a uniform heading, a pair ``delta`` apart is split in ``delta / 90`` of the cells."""
    cells = _cells(300)
    gen = np.random.default_rng(9)
    delta = 6.0
    roads = gen.uniform(0.0, 360.0, len(cells))
    split = np.mean([key.segment_key(c, r) != key.segment_key(c, r + delta) for c, r in zip(cells, roads, strict=True)])
    # 300 cells: binomial standard error sqrt(p (1 - p) / 300) = 0.014 at p = 1/15; four of them
    assert abs(split - delta / 90.0) < 4 * 0.014


def test_a_key_is_its_cell_and_the_centre_of_its_bucket():
    cell = "8a1f2506d887fff"
    # crc32 is the same in every process and on every machine (Python's str hash is salted per process)
    assert key.axis_offset_deg(cell) == 22.5
    assert [key.segment_key(cell, h) for h in (0.0, 22.4, 22.5, 45.0, 112.4, 112.5, 200.0, 292.5, 359.0)] == [
        f"{cell}-d337", f"{cell}-d337", f"{cell}-d067", f"{cell}-d067", f"{cell}-d067", f"{cell}-d157",
        f"{cell}-d157", f"{cell}-d337", f"{cell}-d337"]
