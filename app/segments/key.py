"""A window's atom key: a pure function of its centre and heading, so what is pooled where never depends on order.

(An atom is what pooling adds to; a segment, what is read, is a group of atoms: ``app.segments.layout``.)

Key
---
``<cell>-d<centre>``: the H3 cell of the window's centre (resolution from
the settings, 10 by default, cells about 150 m across) and the direction
bucket its heading falls in. Each cell's circle of headings is cut into
``BUCKETS`` = 4 buckets of ``BUCKET_WIDTH_DEG`` = 90 deg, starting at the
cell's fixed offset ``axis_offset_deg(cell)`` = 22.5 + 45 j deg, with
``j = crc32(cell) mod 2`` (a stable hash: the same on every machine and in
every process, unlike Python's ``hash``). ``<centre>`` is the bucket's
centre heading in whole degrees (rounded down), so an id reads as a
direction (``8a1f2506d887fff-d067``: travel around 67.5 deg). Nothing learned goes in:
no mean heading, no existing segment, no previous window, so every upload
order, shard or replay gives the same key, and pooling (sums) commutes.

Requirements (``docs/architecture.md``, "Segments") and what the buckets give
~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~

* Opposite directions never share a segment: two headings in one bucket are
  less than 90 deg apart, and opposite passes, each up to 15 deg off the
  road, are at least 150 deg apart. Two buckets of 180 deg would not hold
  (for a road running along the border both its directions fall on both
  sides, mixed); three of 120 deg would, but would put the two streets of a
  right-angle crossing into one segment in a quarter of the cells holding
  one (their headings 90 deg apart). Four of 90 deg keep those apart too.
* Passes up to 30 deg apart together: no fixed partition of the circle can
  keep every pair within 30 deg together (chain 30 deg steps from a heading to
  its opposite), so a pair is split exactly when a bucket border lies between
  its two headings. For a border offset uniform relative to the road, the
  chance is ``|delta| / 90`` per cell for a pair ``delta`` apart (1/3 at 30
  deg). What matters for real roads is the spread of window headings on one
  road: a window's heading is one GPS course over ground at its centre time,
  about 1 deg at road speed (``roadahead_sim.gps`` uses 1 deg, growing as
  the car slows), so a pair is a few degrees apart and split in a few per cent
  of cells, at one border.
* Where the borders go: street orientations are not uniform; they peak at
  the grid directions of a city and at its diagonals (Boeing 2019 [2]). The
  offsets are 22.5 deg plus a multiple of 45 deg, so every border lies at
  22.5 deg plus a multiple of 45 deg: a road running at a multiple of 45 deg
  (north-south, east-west, the diagonals) is at least 22.5 deg from every
  border, and all its passes within 22.5 deg of it (45 deg apart) land in one
  segment, in every cell. A road running near 22.5 deg plus a multiple of 45
  deg meets a border in one cell of two (which one depends on the cell's
  hash, so no straight road is split along its whole length).
* Cell borders: a window belongs to the cell of its own centre, never to a
  neighbour's segment because of what is stored there or where the previous
  window went. Where a pass's windows are cut (its start, 50 m steps) moves
  a window's centre along the road and so, near a cell border, which of the
  two cells it lands in; both are cells the road crosses, in driving order,
  and each cell the road crosses is one segment per direction. A straight
  pass gives one segment per cell it crosses, in order, each linked to the
  next. The price: a cell that the road only grazes (a chord shorter than
  the 50 m step) gets a window from only some passes, and so does a cell
  that GPS error of a few metres moves a window into where the road runs
  along a cell edge: such a segment pools part of the passes
  (``benchmarks/bench_segment_layout.py`` counts them). Keeping them out
  needs a rule that reads the pooled data (read while pooling, it would
  make the layout depend on arrival order): ``app.segments.layout`` reads
  the atoms after pooling and joins such an atom to its stretch's.
* Not separated: two roads in one cell in the same direction bucket (a
  frontage road beside a main road) share a segment; separating them needs
  a learned road axis, which would make the layout depend on arrival
  order.
* Stable and shardable: an id never changes and carries its cell.

Segments stored under the former ids (``<cell>-<sector>``, matched by mean
heading) became atoms of the same ids (migration 0007): they keep their rows,
passes and links, get no new windows themselves, and an atom of this form on
their stretch joins them (``app.segments.layout``), so they keep their ids.

References
----------
[1] Uber H3 (https://h3geo.org/docs/core-library/restable): resolution 10
    cells, average edge 75.9 m.
[2] G. Boeing, "Urban spatial order: street network orientation,
    configuration, and entropy", Applied Network Science 4, 67 (2019).
"""

from __future__ import annotations

import zlib

BUCKETS = 4
#: Width of a direction bucket: under 150 deg (opposite passes +-15 deg off), crossing streets apart. [deg]
BUCKET_WIDTH_DEG = 360.0 / BUCKETS
#: Bucket borders sit at this plus a multiple of GRID_STEP_DEG: 22.5 deg clear of multiples of 45 deg. [deg]
BORDER_BASE_DEG = 22.5
GRID_STEP_DEG = 45.0
#: Distinct offsets of a cell's buckets: BUCKET_WIDTH_DEG / GRID_STEP_DEG.
OFFSETS = int(BUCKET_WIDTH_DEG // GRID_STEP_DEG)


def axis_offset_deg(cell: str) -> float:
    """Heading where the cell's first direction bucket begins: 22.5 + 45 j deg, j from a stable hash of ``cell``. [deg]

    >>> axis_offset_deg("8a1f2506d887fff")
    22.5
    """
    return BORDER_BASE_DEG + GRID_STEP_DEG * (zlib.crc32(cell.encode("ascii")) % OFFSETS)


def direction_bucket(cell: str, heading_deg: float) -> int:
    """Index (0 to BUCKETS - 1) of the direction bucket of ``heading_deg`` [deg, clockwise from north] in ``cell``."""
    return int(((heading_deg - axis_offset_deg(cell)) % 360.0) // BUCKET_WIDTH_DEG) % BUCKETS


def bucket_centre_deg(cell: str, bucket: int) -> float:
    """Centre heading of direction bucket ``bucket`` of ``cell``, in [0, 360). [deg]"""
    return (axis_offset_deg(cell) + (bucket + 0.5) * BUCKET_WIDTH_DEG) % 360.0


def segment_key(cell: str, heading_deg: float) -> str:
    """The id of the segment a window with its centre in ``cell`` and heading ``heading_deg`` [deg] belongs to.

    >>> segment_key("8a1f2506d887fff", 80.0)
    '8a1f2506d887fff-d067'
    """
    centre = bucket_centre_deg(cell, direction_bucket(cell, heading_deg))
    return f"{cell}-d{int(centre) % 360:03d}"
