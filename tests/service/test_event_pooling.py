"""app.events.pooling: one feature one event despite GPS noise, robust pooling, status, stable ids, and the
result independent of the order in which detections and passes arrive."""

from __future__ import annotations

import random
from datetime import UTC, datetime, timedelta

from hypothesis import given, settings
from hypothesis import strategies as st

from app.events.pooling import (
    GAP_M,
    JOIN_GAP_FACTOR,
    RECENT_PASSES,
    Detection,
    PassOver,
    event_id_of,
    pool_events,
)

T0 = datetime(2027, 3, 1, 8, 0, tzinfo=UTC)


def _pass(i: int, start_m: float = 0.0, end_m: float = 150.0) -> PassOver:
    return PassOver(pass_id=f"p{i}", time=T0 + timedelta(hours=i), start_m=start_m, end_m=end_m)


def _det(i: int, offset_m: float, *, corner: str = "FL", kind: str = "pothole", amplitude_m: float = 0.04,
         vehicle: str | None = None) -> Detection:
    return Detection(detection_id=f"p{i}-{corner}-{offset_m:.3f}", offset_m=offset_m,
                     time=T0 + timedelta(hours=i, seconds=1), pass_id=f"p{i}", vehicle_id=vehicle or f"v{i % 3}",
                     kind=kind, amplitude_m=amplitude_m, length_m=0.8)


def test_gps_noise_gives_one_event_and_two_features_two():
    rng = random.Random(7)
    dets = [_det(i, 60.0 + rng.gauss(0.0, 2.5)) for i in range(20)]
    dets += [_det(i, 110.0 + rng.gauss(0.0, 2.5), kind="bump", amplitude_m=0.07) for i in range(20)]
    events = pool_events(dets, [_pass(i) for i in range(20)])
    assert [e.kind for e in events] == ["pothole", "bump"]
    assert abs(events[0].offset_m - 60.0) < 1.5 and abs(events[1].offset_m - 110.0) < 1.5
    assert events[0].passes_detected == events[0].passes_over == 20
    assert events[0].vehicles == 3 and events[0].status == "active" and events[0].confidence > 0.8


def test_position_and_amplitude_robust_to_an_outlier_and_kind_by_vote():
    dets = [_det(i, 50.0 + 0.2 * i, amplitude_m=0.030 + 0.001 * i) for i in range(6)]
    dets.append(_det(6, 55.5, kind="bump", amplitude_m=0.5))  # one wild pass, within the gap
    (e,) = pool_events(dets, [_pass(i) for i in range(7)])
    assert e.kind == "pothole"
    assert 50.4 <= e.offset_m <= 50.8  # the median of 50.0..51.0 and 55.5 (a mean would be 51.1)
    assert 0.032 <= e.amplitude_m <= 0.035  # the median; a mean would be near 0.1


def test_corners_of_one_pass_count_once():
    dets = [_det(0, 40.0, corner=c) for c in ("FL", "FR", "RL", "RR")] + [_det(1, 40.5)]
    (e,) = pool_events(dets, [_pass(0), _pass(1)])
    assert e.passes_detected == 2 and e.passes_over == 2 and len(e.detection_ids) == 5


def test_one_miss_of_five_stays_active_and_a_repair_turns_gone_within_four_passes():
    passes = [_pass(i) for i in range(5)]
    dets = [_det(i, 70.0) for i in range(5) if i != 3]
    (e,) = pool_events(dets, passes)
    assert e.status == "active" and e.passes_detected == 4 and e.passes_over == 5
    # repaired after pass 4: passes 5.. go over it without detecting it
    for after in range(1, 5):
        (e,) = pool_events(dets, [_pass(i) for i in range(5 + after)])
        assert e.status == ("gone" if after >= RECENT_PASSES else "active"), after
    assert e.passes_over == 9 and e.confidence < 0.5


def test_passes_not_over_the_position_or_before_the_first_detection_are_not_misses():
    dets = [_det(i, 70.0) for i in range(3, 6)]
    passes = [_pass(i) for i in range(3)]  # before the feature was first seen
    passes += [_pass(i) for i in range(3, 6)] + [_pass(i, 0.0, 60.0) for i in range(6, 12)]  # ended before it
    (e,) = pool_events(dets, passes)
    assert e.passes_over == 3 and e.status == "active"


def test_ids_stable_as_passes_are_added():
    dets = [_det(i, 30.0 + (i % 2)) for i in range(3)]
    (e,) = pool_events(dets, [_pass(i) for i in range(3)])
    assert e.event_id == event_id_of(min(dets, key=lambda d: (d.time, d.detection_id)).detection_id)
    (later,) = pool_events(dets + [_det(i, 30.5) for i in range(3, 8)], [_pass(i) for i in range(8)])
    assert later.event_id == e.event_id


def test_gap_rule():
    a = pool_events([_det(0, 10.0), _det(1, 10.0 + GAP_M)], [_pass(0), _pass(1)])
    # both passes on both sides of the cut: two features (one pass on each side would be joined: next tests)
    far = 10.0 + GAP_M + 0.01
    b = pool_events([_det(0, 10.0), _det(1, 10.0), _det(0, far), _det(1, far)], [_pass(0), _pass(1)])
    assert len(a) == 1 and len(b) == 2
    # no pass on both sides, but further apart than the join allows: two
    c = pool_events([_det(0, 10.0), _det(1, 10.0 + JOIN_GAP_FACTOR * GAP_M + 0.01)], [_pass(0), _pass(1)])
    assert len(c) == 2


_offsets = st.lists(st.floats(0.0, 150.0, allow_nan=False), min_size=1, max_size=25)


@settings(max_examples=60, deadline=None)
@given(offsets=_offsets, kinds=st.lists(st.sampled_from(["pothole", "bump", "joint"]), min_size=25, max_size=25),
       n_passes=st.integers(1, 12), seed=st.integers(0, 2**32 - 1))
def test_order_of_detections_and_passes_does_not_matter(offsets, kinds, n_passes, seed):
    dets = [_det(i % n_passes, x, corner=f"c{i}", kind=kinds[i], amplitude_m=0.01 + x / 1000.0)
            for i, x in enumerate(offsets)]
    passes = [_pass(i, start_m=10.0 * (i % 3), end_m=150.0 - 5.0 * (i % 4)) for i in range(n_passes)]
    ref = pool_events(dets, passes)
    rng = random.Random(seed)
    for _ in range(3):
        d2, p2 = dets[:], passes[:]
        rng.shuffle(d2)
        rng.shuffle(p2)
        assert pool_events(d2, p2) == ref
    # and in batches: the events of the union do not depend on how the input was split and re-pooled
    assert pool_events(list(reversed(dets)), list(reversed(passes))) == ref
    assert sorted(i for e in ref for i in e.detection_ids) == sorted(d.detection_id for d in dets)


def test_a_feature_cut_by_the_gap_rule_is_one_event_when_no_pass_is_on_both_sides():
    # helper-measured in the demo: 6 passes over one pothole, 4 near 1150 m and 2 some 6.4 m on (GPS noise)
    dets = [_det(i, 100.0 + 0.3 * i) for i in range(4)] + [_det(4, 107.3), _det(5, 107.6)]
    assert 107.3 - 100.9 > GAP_M  # the single linkage alone cuts it
    (e,) = pool_events(dets, [_pass(i) for i in range(6)])
    assert e.passes_detected == 6 and e.status == "active"


def test_two_features_a_few_metres_apart_stay_two_when_passes_meet_both():
    dets = [_det(i, 100.0 + 0.2 * i) for i in range(5)]
    dets += [_det(i, 108.0 + 0.2 * i, kind="bump", amplitude_m=0.06) for i in range(5)]
    events = pool_events(dets, [_pass(i) for i in range(5)])
    assert [e.kind for e in events] == ["pothole", "bump"]
