"""The sample-array check of app/contract/validation.py: JSON numbers only, named by index when not."""

from __future__ import annotations

import numpy as np
import pytest

from app.contract.validation import _array


def check(value):
    errors: list[dict] = []
    return _array(errors, "$.x", value), errors


@pytest.mark.parametrize("value", [[0.5, 1.0, 0.0, 2.5], [0, 1, 2], [1, 0.5], [2**63, 1.0], [-0.0, 1e300]])
def test_numbers_pass_as_float64_of_the_same_values(value):
    arr, errors = check(value)
    assert not errors and arr.dtype == np.float64
    assert arr.tolist() == [float(v) for v in value]


@pytest.mark.parametrize(("value", "index", "kind"), [
    ([1.0, 1.0, True, 1.0], 2, "bool"),  # hidden among the values it would become
    ([0.0, False], 1, "bool"),
    ([True, False], 0, "bool"),
    ([0.5, "1.5"], 1, "str"),  # numpy would convert a numeric string
    ([0.5, None], 1, "NoneType"),  # numpy would make it NaN
])
def test_anything_but_a_json_number_is_named_by_its_index(value, index, kind):
    arr, errors = check(value)
    assert arr is None
    assert errors == [{"path": f"$.x[{index}]",
                       "message": f"must be a number ({kind} given: not true, false, a string or null)"}]


def test_nesting_size_range_and_finiteness_are_still_checked():
    assert check([[1.0, 2.0], [3.0, 4.0]])[1] == [{"path": "$.x", "message": "must be a flat array of numbers"}]
    assert check([])[1] == [{"path": "$.x", "message": "must have at least 1 values"}]
    assert check([1.0, 10**400])[1] == [{"path": "$.x[1]", "message": "must be a finite number (too large given)"}]
    assert check([1.0, float("nan")])[1] == [{"path": "$.x[1]",
                                              "message": "must be a finite number (NaN or infinite given)"}]
