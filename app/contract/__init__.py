"""The v1 wire format of a measurement batch, once: its constants, its OpenAPI schema, its validator.

- :mod:`app.contract.constants`: the table every other module takes the contract's numbers and
  names from (sample rates, corners, array names, limits).
- :mod:`app.contract.schemas`: the body as the OpenAPI document shows it (pydantic, documentation only).
- :mod:`app.contract.validation`: the validator the server, the worker and the CLI read a batch with.

It imports no domain (``app.batches``, ``app.segments``, ...) and no database (``tests/estimator/test_layering.py``):
the server, the CLI and the tests all read a batch the same way.
"""
