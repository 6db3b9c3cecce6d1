"""RoadAhead's numeric core: from suspension signals to ISO 8608 classes and IRI.

Usable on its own (in a car, a notebook or the CLI); it imports nothing from
``app``. The chain follows the thesis of Madhusudhana (Chalmers) with the corrections
of ``docs/method.md``:

``vehicle`` (quarter car, damper map) -> ``observer`` (H-infinity synthesis,
Kalman baseline) -> ``chain`` (the linear filter from sensors to the rebuilt
road, run as second-order sections) -> ``spatial`` (distance, resampling) ->
``spectrum`` (Welch PSD) -> ``iso8608`` (classes, fits, octave bands) and
``iri`` (ASTM E1926) -> ``windows`` (100 m windows, corrected and classed) ->
``trip`` (the streaming processor), composed for a whole drive by ``pipeline``. The simulator
of roads, cars and sensors for tests, benchmarks and the demo is apart, in
``roadahead_sim`` (the optional extra ``[sim]``), and this package never imports it.
"""

__version__ = "0.1.0"
