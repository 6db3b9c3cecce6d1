"""Pooling road-event detections of one segment and direction into events: pure, no database.

Input: the detections (each with its offset along the path, in metres, on one axis for all of them), and the
passes over that stretch (each with the offset range it covered). Output: the events. The result is a function
of the two *sets*: it is recomputed from them, never updated in place, so it does not depend on the order in
which detections or passes arrive (``tests/service/test_event_pooling.py`` checks it under permutations).

Clustering
----------
The detections are sorted by offset (ties by id) and cut wherever two consecutive offsets are more than
``GAP_M`` apart (single linkage along the path). GPS puts one feature's detections a few metres apart
(standard deviation about 2-3 m); ``GAP_M`` = 6 m is about twice that, so one feature is rarely cut, and two
features closer than 6 m are one event (a damper meets them as one). GPS errors of two passes can still put one
feature's detections more than 6 m apart (seen in the demo: 4 passes and 2 passes, 6.4 m between them); a pass
meets a feature once, so two neighbouring groups at most ``JOIN_GAP_FACTOR`` x ``GAP_M`` apart that share no pass
are joined, while two features a few metres apart, which the same passes meet, stay two.

Pooling
-------
Each pass counts once whatever number of its wheels or corners detected the feature: a pass's detections in a
cluster are first reduced to the pass's median offset and median amplitude and length. Then:

* ``offset_m``, ``amplitude_m``, ``length_m``: medians over the passes (robust: one outlying pass moves none);
* ``kind``: the vote of the detections, each pass's vote split evenly among its detections; a tie goes to the
  first of ``EVENT_KINDS``;
* ``passes_over``: the distinct passes, since the first detection, whose covered range holds the event's offset,
  and every pass that detected it;
* ``status``: ``gone`` when none of the last ``RECENT_PASSES`` (3) passes over it, by pass time, detected it;
  else ``active``. So a feature missed by one pass of five stays active, and a repaired one turns gone at the
  third pass after the repair;
* ``confidence`` = ``support * detection_rate * agreement``:
  ``support = 1 - exp(-passes_detected / SUPPORT_PASSES)`` (SUPPORT_PASSES = 2: one pass 0.39, three 0.78,
  five 0.92), ``detection_rate = passes_detected / passes_over``, and
  ``agreement = 1 / (1 + (spread_m / AGREEMENT_M)^2)`` with ``spread_m`` the robust standard deviation
  (1.4826 x median absolute deviation) of the passes' offsets and AGREEMENT_M = 6 m: the GPS error of a few
  metres costs little (2.5 m: 0.85), a spread as wide as the gap rule (features merged, a bad fix) halves it.

Ids
---
``event_id`` is made from the earliest detection (by time, then detection id): later passes never renumber an
event. An event that a new detection joins to an earlier-found one takes the earlier one's id.
"""

from __future__ import annotations

import hashlib
import math
import statistics
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import datetime

import numpy as np

#: Kinds of road event, in the order a tied vote is broken.
EVENT_KINDS: tuple[str, ...] = ("pothole", "bump", "joint")
#: Consecutive detections (sorted by offset) further apart than this belong to different events. [m]
GAP_M = 6.0
#: Neighbouring groups up to this many gaps apart are one event when no pass is in both (a pass meets a feature
#: once: GPS noise, not two features, put its detections on both sides of a cut). [-]
JOIN_GAP_FACTOR = 2.0
#: An event is gone when none of its last RECENT_PASSES passes detected it.
RECENT_PASSES = 3
#: Passes for the support term of the confidence to reach 1 - 1/e. [passes]
SUPPORT_PASSES = 2.0
#: Spread of the passes' offsets at which the agreement term is 1/2: GPS noise (2-3 m) costs little. [m]
AGREEMENT_M = 6.0
#: Median absolute deviation to standard deviation, for a normal distribution.
MAD_TO_SD = 1.4826


@dataclass(frozen=True, slots=True)
class Detection:
    """One detection of one feature by one pass (one corner of one trip)."""

    detection_id: str  # stable and unique (e.g. from the batch, the corner and the detection's index)
    offset_m: float  # along the segment's driven path, on the axis the passes' ranges use [m]
    time: datetime  # when the car was over the feature (aware)
    pass_id: str
    vehicle_id: str
    kind: str
    amplitude_m: float  # depth or height [m]
    length_m: float  # extent along the direction of travel [m]


@dataclass(frozen=True, slots=True)
class PassOver:
    """One pass over the stretch: the offset range it covered, on the detections' axis."""

    pass_id: str
    time: datetime
    start_m: float
    end_m: float


@dataclass(frozen=True, slots=True)
class PooledEvent:
    event_id: str
    kind: str
    offset_m: float
    amplitude_m: float
    length_m: float
    confidence: float
    passes_detected: int
    passes_over: int
    vehicles: int
    first_seen: datetime
    last_seen: datetime
    last_pass: datetime  # the newest pass over it (detected or not): when it last changed
    status: str  # "active" | "gone"
    offset_spread_m: float  # robust standard deviation of the passes' offsets [m]
    detection_ids: tuple[str, ...]  # its detections, sorted


def event_id_of(earliest_detection_id: str) -> str:
    """The stable id of the event whose earliest detection is ``earliest_detection_id``."""
    return "ev-" + hashlib.blake2b(earliest_detection_id.encode(), digest_size=10).hexdigest()


def clusters(detections: Iterable[Detection], gap_m: float = GAP_M) -> list[list[Detection]]:
    """The detections cut into groups along the path: a new group wherever consecutive offsets differ by > ``gap_m``;
    then neighbouring groups at most ``JOIN_GAP_FACTOR * gap_m`` apart that no pass is in both of are joined (module
    docstring)."""
    ds = list(detections)
    groups = cluster_indices([d.offset_m for d in ds], [d.detection_id for d in ds], [d.pass_id for d in ds], gap_m)
    return [[ds[k] for k in group] for group in groups]


def cluster_indices(offsets_m: Sequence[float], detection_ids: Sequence[str], pass_ids: Sequence[str],
                    gap_m: float = GAP_M) -> list[list[int]]:
    """:func:`clusters` on columns: the groups as indices into them, each in offset order (ties by id)."""
    order = sorted(range(len(offsets_m)), key=lambda k: (offsets_m[k], detection_ids[k]))
    cut: list[list[int]] = []
    for k in order:
        if cut and offsets_m[k] - offsets_m[cut[-1][-1]] <= gap_m:
            cut[-1].append(k)
        else:
            cut.append([k])
    out: list[list[int]] = []
    for group in cut:
        if (out and offsets_m[group[0]] - offsets_m[out[-1][-1]] <= JOIN_GAP_FACTOR * gap_m
                and not {pass_ids[k] for k in group} & {pass_ids[k] for k in out[-1]}):
            out[-1].extend(group)
        else:
            out.append(group)
    return out


def _robust_sd(xs: Sequence[float]) -> float:
    if len(xs) < 2:
        return 0.0
    med = statistics.median(xs)
    return MAD_TO_SD * statistics.median([abs(x - med) for x in xs])


def _vote(by_pass: dict[str, list[Detection]]) -> str:
    """The kind of a cluster whose detections are ``by_pass`` (each pass's vote split among its detections)."""
    votes: dict[str, float] = defaultdict(float)
    for ds in by_pass.values():
        for d in ds:
            votes[d.kind] += 1.0 / len(ds)
    known = [k for k in EVENT_KINDS if k in votes] + sorted(k for k in votes if k not in EVENT_KINDS)
    # (sums of 1/n differ in the last bit by order of addition: compare rounded)
    return max(known, key=lambda k: (round(votes[k], 9), -known.index(k)))


class PassIndex:
    """The passes over a stretch, with their ranges as arrays: which of them hold an offset, in one comparison
    (made once for the many :func:`pool_cluster` calls on one stretch)."""

    __slots__ = ("pass_ids", "times", "start_m", "end_m")

    def __init__(self, passes: Iterable[PassOver]):
        ps = list(passes)
        self.pass_ids: Sequence[str] = [p.pass_id for p in ps]
        self.times: Sequence[datetime] = [p.time for p in ps]
        self.start_m = np.array([p.start_m for p in ps], dtype=float)
        self.end_m = np.array([p.end_m for p in ps], dtype=float)

    @classmethod
    def of_columns(cls, pass_ids: Sequence[str], times: Sequence[datetime], start_m: np.ndarray,
                   end_m: np.ndarray) -> PassIndex:
        """The index of passes given as columns (no :class:`PassOver` made until one holds an offset)."""
        index = cls.__new__(cls)
        index.pass_ids, index.times, index.start_m, index.end_m = pass_ids, times, start_m, end_m
        return index

    def holding(self, offset_m: float) -> list[PassOver]:
        """The passes whose range holds ``offset_m`` (``start_m <= offset_m <= end_m``), in their order."""
        hit = np.flatnonzero((self.start_m <= offset_m) & (offset_m <= self.end_m))
        return [PassOver(pass_id=self.pass_ids[k], time=self.times[k], start_m=float(self.start_m[k]),
                         end_m=float(self.end_m[k])) for k in hit.tolist()]


def pass_medians(values: Sequence[float], pass_ids: Sequence[str]) -> list[float]:
    """Each pass's median of ``values`` (one a detection), the passes in the order they first appear: a pass
    counts once however many of its corners detected the feature. The event's offset is the median of these."""
    by_pass: dict[str, list[float]] = defaultdict(list)
    for x, pid in zip(values, pass_ids, strict=True):
        by_pass[pid].append(x)
    return [statistics.median(xs) for xs in by_pass.values()]


def pool_cluster(members: Sequence[Detection], passes: Iterable[PassOver] | PassIndex) -> PooledEvent:
    """One event from one cluster's detections and the passes over the stretch."""
    index = passes if isinstance(passes, PassIndex) else PassIndex(passes)
    by_pass: dict[str, list[Detection]] = defaultdict(list)
    for d in members:
        by_pass[d.pass_id].append(d)
    pass_offsets = pass_medians([d.offset_m for d in members], [d.pass_id for d in members])
    pass_amplitudes = [statistics.median([d.amplitude_m for d in ds]) for ds in by_pass.values()]
    pass_lengths = [statistics.median([d.length_m for d in ds]) for ds in by_pass.values()]
    offset = statistics.median(pass_offsets)
    first = min(members, key=lambda d: (d.time, d.detection_id))
    first_seen = first.time
    last_seen = max(d.time for d in members)
    # the passes over its position since it was first detected, with the time of each; a detecting pass counts
    # (at its first detection's time) even where its covered range was not stored
    over: dict[str, datetime] = {pid: min(d.time for d in ds) for pid, ds in by_pass.items()}
    for p in index.holding(offset):
        if p.time >= first_seen and p.pass_id not in by_pass:
            t = over.get(p.pass_id)
            over[p.pass_id] = p.time if t is None else min(t, p.time)
    recent = sorted(over.items(), key=lambda kv: (kv[1], kv[0]))[-RECENT_PASSES:]
    status = "active" if any(pid in by_pass for pid, _t in recent) else "gone"
    spread = _robust_sd(pass_offsets)
    detected, n_over = len(by_pass), len(over)
    support = 1.0 - math.exp(-detected / SUPPORT_PASSES)
    agreement = 1.0 / (1.0 + (spread / AGREEMENT_M) ** 2)
    confidence = support * (detected / n_over) * agreement
    return PooledEvent(
        event_id=event_id_of(first.detection_id), kind=_vote(by_pass), offset_m=offset,
        amplitude_m=statistics.median(pass_amplitudes), length_m=statistics.median(pass_lengths),
        confidence=round(confidence, 3), passes_detected=detected, passes_over=n_over,
        vehicles=len({d.vehicle_id for d in members}), first_seen=first_seen, last_seen=last_seen,
        last_pass=max(over.values()), status=status, offset_spread_m=spread,
        detection_ids=tuple(sorted(d.detection_id for d in members)))


def pool_events(detections: Iterable[Detection], passes: Iterable[PassOver], gap_m: float = GAP_M) -> list[PooledEvent]:
    """The events of one segment and direction, in offset order (ties by id)."""
    spans = PassIndex(passes)
    events = [pool_cluster(c, spans) for c in clusters(detections, gap_m)]
    return sorted(events, key=lambda e: (e.offset_m, e.event_id))
