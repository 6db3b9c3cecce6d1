"""Whole processes and live servers (uvicorn children, brokers, a built wheel, long fleets).

Every test here is marked ``integration`` (tests/conftest.py): ``make test`` runs them, ``make test-fast`` does not.
"""
