"""RoadAhead's tests, by kind: ``estimator/``, ``contract/``, ``service/``, ``e2e/``, ``browser/``.

A package so that test modules of the same name in two folders do not clash, and so that the benchmarks
(which put the repository root on ``sys.path``) import the shared factories as ``tests.factories``.
"""
