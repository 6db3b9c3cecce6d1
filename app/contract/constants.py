"""The v1 batch contract's constants (docs/api.md, "Uploading measurement batches"), one table.

Every module that needs a rate limit, a corner name or a limit of the batch body takes it from here.
It imports no library (no pydantic, no numpy): the CLI's ``process`` and ``simulate`` read it without a
validation library (``tests/service/test_start_imports.py``). The sample rate range is the estimator's, from
:mod:`estimator.limits` (which imports nothing either): a batch may have the rates the estimator processes.
"""

from __future__ import annotations

from typing import Final, Literal, get_args

from estimator.limits import SAMPLE_RATE_RANGE_HZ as SAMPLE_RATE_RANGE_HZ

#: A corner of the car, as a key of ``corners``.
CornerName = Literal["FL", "FR", "RL", "RR"]
CORNERS: Final[tuple[CornerName, ...]] = get_args(CornerName)
#: The sample arrays of a corner; one of the last two (the damper's channel) is given.
CORNER_KEYS: Final = ("sprung_accel_mps2", "deflection_m", "damper_current_a", "damper_force_n")
#: The arrays of ``gps``, one value per fix.
GPS_KEYS: Final = ("t_s", "lat", "lon", "speed_mps", "heading_deg")
#: The fields of a batch body, all required.
BATCH_FIELDS: Final = ("batch_id", "trip_id", "seq", "start_time", "sample_rate_hz", "corners", "gps")
#: The longest ``trip_id``. [characters]
TRIP_ID_MAX_CHARS: Final = 200
#: The largest ``seq``: ``app.inputs.INT32_MAX - 1``, as the worker stores ``seq + 1`` (the trip's next
#: chunk) in an INTEGER column too (``tests/contract/test_cli_batch_input.py`` holds them equal).
MAX_SEQ: Final = 2**31 - 2
#: A batch's samples span at least this long (the validator's message says "one second"). [s]
MIN_BATCH_DURATION_S: Final = 1.0
#: The fewest GPS fixes a batch may carry (the validator's and ``roadahead_sim.writer``'s messages say "two").
MIN_GPS_FIXES: Final = 2
#: GPS at least 1 Hz: no gap between fixes longer than this. [s]
MAX_GPS_GAP_S: Final = 1.0 + 1e-6
#: A batch's GPS overlaps its samples when a fix lies within their time span widened by this on each
#: side: at 1 Hz the fix nearest an edge of the span may lie up to one interval outside it. [s]
GPS_OVERLAP_MARGIN_S: Final = MAX_GPS_GAP_S
#: The range of each GPS array's values: inclusive, but ``heading_deg`` excludes its upper end (360 is 0).
GPS_RANGES: Final = (("lat", -90, 90), ("lon", -180, 180), ("speed_mps", 0, 150), ("heading_deg", 0, 360))
#: Road events' severity by amplitude (depth or height): (band, upper bound inclusive [m]), the last unbounded.
#: The LTPP Distress Identification Manual's pothole depth bands, used for every kind.
EVENT_SEVERITY_BANDS_M: Final = (("low", 0.025), ("medium", 0.050), ("high", None))
EventSeverity = Literal["low", "medium", "high"]
