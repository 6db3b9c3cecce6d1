"""The published OpenAPI document says what is sent (app/openapi.py): problem+json errors, true media types.

Issue 9 (5): errors are RFC 9457 problem documents (``application/problem+json``) but were documented
as ``application/json`` (or not at all), and ``/metrics`` (Prometheus text) as JSON. These read the
document the app serves and compare it with what the same app answers.
"""

from __future__ import annotations

import pytest

from tests.factories.service import bearer

# /map/config.json needs a token: it carries the tile URL, whose query may hold a key (api.md, map.md)
OPEN_OPERATIONS = {("get", "/healthz"), ("get", "/readyz"), ("get", "/metrics"), ("get", "/map"),
                   ("get", "/map/iso8608.json")}


@pytest.fixture(scope="module")
def doc(client) -> dict:
    r = client.get("/openapi.json")
    assert r.status_code == 200
    return r.json()


def operations(doc):
    for path, item in doc["paths"].items():
        for method, op in item.items():
            yield method, path, op


def test_every_error_response_is_a_problem_document(doc):
    assert {"type", "title", "status", "detail"} <= set(doc["components"]["schemas"]["Problem"]["required"])
    assert "errors" in doc["components"]["schemas"]["Problem"]["properties"]
    for method, path, op in operations(doc):
        for code, response in op["responses"].items():
            if code[0] in "45" and (method, path) != ("get", "/readyz"):
                assert response["content"] == {"application/problem+json": {
                    "schema": {"$ref": "#/components/schemas/Problem"}}}, (method, path, code)


def test_every_operation_that_needs_a_token_documents_401_and_the_open_ones_need_none(doc):
    for method, path, op in operations(doc):
        if (method, path) in OPEN_OPERATIONS or path.startswith(("/map/static/", "/map/vendor/")):
            assert op["security"] == [], (method, path)
            assert "401" not in op["responses"], (method, path)
        else:
            assert "security" not in op and doc["security"] == [{"bearer": []}], (method, path)
            assert "401" in op["responses"], (method, path)


def test_body_operations_document_400_413_415_422(doc):
    for method, path, op in operations(doc):
        if "requestBody" in op:
            assert {"400", "413", "415", "422"} <= set(op["responses"]), (method, path)


def test_metrics_is_documented_as_the_prometheus_text_it_sends(client, doc):
    documented = set(doc["paths"]["/metrics"]["get"]["responses"]["200"]["content"])
    sent = client.get("/metrics").headers["content-type"]
    assert documented == {sent}
    assert sent.startswith("text/plain")


def test_the_map_page_is_documented_as_html(doc):
    assert set(doc["paths"]["/map"]["get"]["responses"]["200"]["content"]) == {"text/html"}


def test_readiness_documents_its_own_503_body(doc):
    r503 = doc["paths"]["/readyz"]["get"]["responses"]["503"]
    assert r503["content"]["application/json"]["schema"] == {"$ref": "#/components/schemas/Readiness"}


def test_a_405_allows_every_method_of_the_path(client, admin_token):
    r = client.request("PUT", "/v1/batches", headers=bearer(admin_token))
    assert r.status_code == 405
    assert r.headers["content-type"].startswith("application/problem+json")
    assert {m.strip() for m in r.headers["allow"].split(",")} == {"GET", "POST"}


def test_the_map_static_files_are_documented_with_the_media_types_sent(client, doc):
    for mount in ("/map/static", "/map/vendor/leaflet"):
        op = doc["paths"][f"{mount}/{{file_path}}"]["get"]
        assert op["security"] == []
        documented = set(op["responses"]["200"]["content"])
        for name in op["parameters"][0]["schema"]["enum"]:
            r = client.get(f"{mount}/{name}")
            assert r.status_code == 200, (mount, name)
            assert r.headers["content-type"].split(";")[0] in documented, (mount, name, r.headers["content-type"])
        r = client.get(f"{mount}/no-such-file.js")
        assert r.status_code == 404 and r.headers["content-type"].startswith("application/problem+json")
