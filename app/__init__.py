"""RoadAhead application layer: the ``roadahead`` command line (:mod:`app.cli`)."""
