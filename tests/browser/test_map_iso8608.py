"""``GET /map/iso8608.json``: ISO 8608's class table as the map page draws it, made from ``estimator.iso8608``.

Issue 10 ("one shape for each thing"): the page carried a copy of the class table
(``app/map/static/iso8608.js``) next to the estimator's; now the server serves the
estimator's and the page reads it (the browser side: ``tests/browser/test_map_browser.py``).
"""

from __future__ import annotations

import math

import pytest

from estimator.iso8608 import ISO8608_BAND_CYCLES_PER_M, ISO8608_CLASSES, ISO8608_WAVINESS, N0_CYCLES_PER_M


@pytest.fixture(scope="module")
def table(client) -> dict:
    r = client.get("/map/iso8608.json")  # no token: the page reads it before it has one
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "application/json"
    return r.json()


def test_the_table_is_the_estimators(table):
    assert table["n0_cycles_per_m"] == N0_CYCLES_PER_M == 0.1
    assert table["waviness"] == ISO8608_WAVINESS == 2.0
    assert table["band_cycles_per_m"] == list(ISO8608_BAND_CYCLES_PER_M) == [0.011, 2.83]
    assert [c["letter"] for c in table["classes"]] == [c.letter for c in ISO8608_CLASSES] == list("ABCDEFGH")
    for got, want in zip(table["classes"], ISO8608_CLASSES, strict=False):
        assert got["lower_gd_n0_m3"] == want.lower_gd_n0_m3, want.letter  # the same doubles, not approximately
        assert got["mean_gd_n0_m3"] == want.mean_gd_n0_m3, want.letter
        if math.isfinite(want.upper_gd_n0_m3):
            assert got["upper_gd_n0_m3"] == want.upper_gd_n0_m3, want.letter
        else:
            assert got["upper_gd_n0_m3"] is None, want.letter  # JSON has no infinity


def test_the_table_has_the_values_the_page_carried_before(table):
    """The copy map.js's iso8608.js held (edd1289): class k (A = 0) has the geometric mean 16e-6 4^k and the
    limits 2^(2k+3)e-6 .. 2^(2k+5)e-6 [m^3], A with no lower and H with no upper limit."""
    for k, c in enumerate(table["classes"]):
        assert c["mean_gd_n0_m3"] == 16e-6 * 4**k
        assert c["lower_gd_n0_m3"] == (0.0 if k == 0 else 2 ** (2 * k + 3) * 1e-6)
        assert c["upper_gd_n0_m3"] == (None if k == 7 else 2 ** (2 * k + 5) * 1e-6)


def test_the_table_is_documented_as_open_json(client):
    doc = client.get("/openapi.json").json()
    op = doc["paths"]["/map/iso8608.json"]["get"]
    assert op["security"] == [] and "401" not in op["responses"]
    assert op["responses"]["200"]["content"] == {"application/json": {"schema": {
        "$ref": "#/components/schemas/Iso8608Table"}}}
    schema = doc["components"]["schemas"]
    assert set(schema["Iso8608Table"]["required"]) == {"n0_cycles_per_m", "waviness", "band_cycles_per_m", "classes"}
    assert set(schema["Iso8608Class"]["required"]) == {"letter", "lower_gd_n0_m3", "mean_gd_n0_m3", "upper_gd_n0_m3"}
