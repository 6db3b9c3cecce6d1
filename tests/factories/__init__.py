"""What the tests and the benchmarks build alike, in one place (the benchmarks import ``tests.factories.*``).

- :mod:`.services`: PostgreSQL, Redis and RabbitMQ for a test (skipped when unreachable, unless
  ``ROADAHEAD_REQUIRE_SERVICES=1``), fresh PostgreSQL databases.
- :mod:`.service`: the app's settings and databases for tests, and its HTTP API as a client calls it
  (register a model and a vehicle, post a batch, wait until it is processed).
- :mod:`.processes`: free ports, child processes started and stopped, a live ``uvicorn`` server.
- :mod:`.drives`: simulated drives cut into v1 batches, and more corners of one.
- :mod:`.segments`: synthetic windows and road passes for pooling, and a network of stored segments.
- :mod:`.browser`: how Debian's Chromium is launched headless.

Nothing here imports pytest at module level but :mod:`.services` and :mod:`.service` (their helpers skip
or fail a test); the benchmarks use the others.
"""
