"""The request guard (app/guard.py) and the batch body decoding: closed to the unauthenticated, bounded bodies.

Issue 9: a body without a token was read and parsed whole before its 401 (a 60 MiB one took 7.3 s
and 550 MB to be refused); deeply nested JSON gave a 500; gzip with trailing garbage and UTF-16
bodies were accepted. Each request here is sent to the ASGI app itself with a ``receive`` that
counts the body chunks the app took, so "refused before a byte of the body was read" is asserted
as a count (0 chunks), not as a time.
"""

from __future__ import annotations

import gzip
import json

import pytest
from fastapi.testclient import TestClient

from tests.factories.service import bearer, register_model, register_vehicle

BATCH_LIMIT_BYTES = 256 * 1024
SMALL_LIMIT_BYTES = 64 * 1024
CHUNK_BYTES = 16 * 1024
#: Every route that takes a body, with the role it needs.
BODY_ROUTES = (("/v1/road-ahead", None), ("/v1/vehicle-models", "admin"), ("/v1/vehicles", "admin"),
               ("/v1/tokens", "admin"), ("/v1/batches", "vehicle"))


@pytest.fixture(scope="module")
def settings_overrides():
    return {"max_body_bytes": BATCH_LIMIT_BYTES, "max_small_body_bytes": SMALL_LIMIT_BYTES}


@pytest.fixture(scope="module")
def tokens(client, admin_token):
    vehicle = register_vehicle(client, admin_token, label="guard")
    r = client.post("/v1/tokens", json={"role": "viewer", "label": "guard"}, headers=bearer(admin_token))
    assert r.status_code == 201, r.text
    return {"admin": admin_token, "vehicle": vehicle.token, "viewer": r.json()["token"]}


class Upload:
    """One request sent straight to the ASGI app; ``chunks_read`` counts the body chunks it received."""

    def __init__(self, client: TestClient, path: str, chunks: list[bytes], *, token: str | None = None,
                 content_type: str = "application/json", declare_length: bool = True, extra_headers=()):
        headers = [(b"content-type", content_type.encode())] + [(k.encode(), v.encode()) for k, v in extra_headers]
        if token is not None:
            headers.append((b"authorization", f"Bearer {token}".encode()))
        if declare_length:
            headers.append((b"content-length", str(sum(map(len, chunks))).encode()))
        self.scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "POST",
                      "scheme": "http", "path": path, "raw_path": path.encode(), "root_path": "", "query_string": b"",
                      "headers": headers, "client": ("127.0.0.1", 1), "server": ("testserver", 80)}
        self.chunks, self.chunks_read, self.messages = chunks, 0, []
        client.portal.call(self._run, client.app)

    async def _receive(self):
        if self.chunks_read >= len(self.chunks):
            return {"type": "http.disconnect"}
        self.chunks_read += 1
        more = self.chunks_read < len(self.chunks)
        return {"type": "http.request", "body": self.chunks[self.chunks_read - 1], "more_body": more}

    async def _send(self, message):
        self.messages.append(message)

    async def _run(self, app):
        await app(dict(self.scope), self._receive, self._send)

    @property
    def status(self) -> int:
        return next(m["status"] for m in self.messages if m["type"] == "http.response.start")

    @property
    def content_type(self) -> str:
        start = next(m for m in self.messages if m["type"] == "http.response.start")
        return dict(start["headers"]).get(b"content-type", b"").decode()

    def problem(self) -> dict:
        assert self.content_type.startswith("application/problem+json"), self.content_type
        body = json.loads(b"".join(m.get("body", b"") for m in self.messages if m["type"] == "http.response.body"))
        assert body["status"] == self.status
        return body


def chunked(body: bytes, size: int = CHUNK_BYTES) -> list[bytes]:
    return [body[i:i + size] for i in range(0, len(body), size)] or [b""]


def big_json(n_bytes: int) -> bytes:
    return b'{"label": "' + b"x" * n_bytes + b'"}'


@pytest.mark.parametrize("path", [p for p, _ in BODY_ROUTES])
def test_no_token_is_refused_before_the_body_is_read(client, path):
    up = Upload(client, path, chunked(big_json(BATCH_LIMIT_BYTES // 2)))
    assert up.status == 401
    assert up.problem()["detail"] == "a bearer token is required"
    assert up.chunks_read == 0


@pytest.mark.parametrize("path", [p for p, _ in BODY_ROUTES])
def test_unknown_token_is_refused_before_the_body_is_read(client, path):
    up = Upload(client, path, chunked(big_json(BATCH_LIMIT_BYTES // 2)), token="ra_veh_" + "x" * 43)
    assert up.status == 401 and up.chunks_read == 0


@pytest.mark.parametrize("path,role", [r for r in BODY_ROUTES if r[1] is not None])
def test_a_token_without_the_role_is_refused_before_the_body_is_read(client, tokens, path, role):
    other = "viewer" if role == "admin" else "admin"
    up = Upload(client, path, chunked(big_json(SMALL_LIMIT_BYTES // 2)), token=tokens[other])
    assert up.status == 403 and up.chunks_read == 0, up.messages[:1]


@pytest.mark.parametrize("path,limit", [("/v1/tokens", SMALL_LIMIT_BYTES), ("/v1/road-ahead", SMALL_LIMIT_BYTES),
                                        ("/v1/batches", BATCH_LIMIT_BYTES)])
def test_a_declared_length_over_the_limit_is_413_before_the_body_is_read(client, tokens, path, limit):
    token = tokens["vehicle" if path == "/v1/batches" else "admin"]
    up = Upload(client, path, chunked(big_json(limit + 1)), token=token)
    assert up.status == 413 and up.chunks_read == 0
    assert str(limit) in up.problem()["detail"]


@pytest.mark.parametrize("path,limit", [("/v1/tokens", SMALL_LIMIT_BYTES), ("/v1/vehicle-models", SMALL_LIMIT_BYTES),
                                        ("/v1/batches", BATCH_LIMIT_BYTES)])
def test_a_chunked_body_over_the_limit_is_413_once_it_passes_it(client, tokens, path, limit):
    token = tokens["vehicle" if path == "/v1/batches" else "admin"]
    chunks = chunked(big_json(2 * limit))
    up = Upload(client, path, chunks, token=token, declare_length=False)
    assert up.status == 413
    assert up.chunks_read == limit // CHUNK_BYTES + 1 < len(chunks)  # stopped at the first chunk past the limit


def nested(depth: int) -> bytes:
    return b'{"role": "viewer", "label": ' + b"[" * depth + b"]" * depth + b"}"


@pytest.mark.parametrize("path,role,depth", [("/v1/tokens", "admin", 65), ("/v1/vehicle-models", "admin", 65),
                                             ("/v1/road-ahead", "viewer", 65), ("/v1/tokens", "admin", 20_000),
                                             ("/v1/vehicle-models", "admin", 20_000),
                                             ("/v1/road-ahead", "viewer", 20_000),
                                             # a batch is parsed by orjson first (its own bound, 1024 levels,
                                             # in C); past that, the standard decoder's fallback is bounded
                                             ("/v1/batches", "vehicle", 20_000)])
def test_json_nested_deeper_than_64_is_422_naming_the_bound(client, tokens, path, role, depth):
    r = client.post(path, content=nested(depth), headers={**bearer(tokens[role]), "Content-Type": "application/json"})
    assert r.status_code == 422, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    assert "deeper than 64" in r.json()["detail"]


def test_a_batch_nested_65_deep_is_422_not_500(client, tokens):
    r = client.post("/v1/batches", content=nested(65), headers={**bearer(tokens["vehicle"]),
                                                                 "Content-Type": "application/json"})
    assert r.status_code == 422, r.text


def test_json_nested_64_deep_is_parsed(client, tokens):
    r = client.post("/v1/tokens", content=nested(63), headers={**bearer(tokens["admin"]),
                                                                "Content-Type": "application/json"})
    assert r.status_code == 422, r.text  # parsed, then refused by the schema (label is a string), not by depth
    assert "deeper" not in r.json()["detail"]


@pytest.mark.parametrize("encoding", ["utf-16", "utf-16-le", "utf-16-be", "utf-32"])
@pytest.mark.parametrize("path,role", [("/v1/tokens", "admin"), ("/v1/batches", "vehicle")])
def test_a_body_not_in_utf8_is_415_naming_its_encoding(client, tokens, encoding, path, role):
    body = json.dumps({"role": "viewer", "label": "utf-16 client"}).encode(encoding)
    r = client.post(path, content=body, headers={**bearer(tokens[role]), "Content-Type": "application/json"})
    assert r.status_code == 415, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    assert "UTF-8" in r.json()["detail"] and encoding.split("-")[0].upper() in r.json()["detail"]


def test_a_charset_other_than_utf8_is_415(client, tokens):
    r = client.post("/v1/tokens", content=b'{"role": "viewer"}',
                    headers={**bearer(tokens["admin"]), "Content-Type": "application/json; charset=iso-8859-1"})
    assert r.status_code == 415 and "iso-8859-1" in r.json()["detail"]


def test_a_non_json_content_type_on_a_small_route_is_415(client, tokens):
    r = client.post("/v1/tokens", content=b'{"role": "viewer"}',
                    headers={**bearer(tokens["admin"]), "Content-Type": "text/plain"})
    assert r.status_code == 415 and "text/plain" in r.json()["detail"]


def gzip_post(client, token: str, body: bytes):
    return client.post("/v1/batches", content=body,
                       headers={**bearer(token), "Content-Type": "application/json", "Content-Encoding": "gzip"})


def test_gzip_with_trailing_garbage_is_400(client, tokens):
    body = gzip.compress(b'{"batch_id": "x"}') + b"trailing garbage"
    r = gzip_post(client, tokens["vehicle"], body)
    assert r.status_code == 400, r.text
    assert "trailing garbage" in r.json()["detail"]


def test_gzip_of_two_members_is_one_body(client, tokens):
    # RFC 1952 section 2.2: a gzip file is a series of members; the body decodes (and is then refused by validation)
    body = gzip.compress(b'{"batch_id": ') + gzip.compress(b'"x"}')
    r = gzip_post(client, tokens["vehicle"], body)
    assert r.status_code == 422, r.text
    assert "not valid JSON" not in r.json()["detail"]


def test_gzip_on_a_small_route_is_415(client, tokens):
    r = client.post("/v1/tokens", content=gzip.compress(b'{"role": "viewer"}'),
                    headers={**bearer(tokens["admin"]), "Content-Type": "application/json",
                             "Content-Encoding": "gzip"})
    assert r.status_code == 415 and "gzip" in r.json()["detail"]


def test_small_routes_still_answer(client, tokens):
    r = client.post("/v1/tokens", json={"role": "viewer", "label": "after the guard"}, headers=bearer(tokens["admin"]))
    assert r.status_code == 201, r.text
    model_id = register_model(client, tokens["admin"], name="guard-2")
    assert client.get(f"/v1/vehicle-models/{model_id}", headers=bearer(tokens["viewer"])).status_code == 200


def test_a_gzip_batch_over_the_limit_once_inflated_is_413(client, tokens):
    bomb = gzip.compress(b'{"batch_id": "' + b" " * (2 * BATCH_LIMIT_BYTES) + b'"}', compresslevel=9)
    assert len(bomb) < BATCH_LIMIT_BYTES // 10  # small on the wire
    r = gzip_post(client, tokens["vehicle"], bomb)
    assert r.status_code == 413 and "inflated" in r.json()["detail"]


def test_a_batch_with_nan_still_reaches_validation(client, tokens):
    # orjson refuses NaN; the standard decoder's fallback (after the UTF-8 and depth checks) parses it
    r = client.post("/v1/batches", content=b'{"batch_id": "x", "sample_rate_hz": NaN}',
                    headers={**bearer(tokens["vehicle"]), "Content-Type": "application/json"})
    assert r.status_code == 422, r.text
    assert r.json()["detail"] != "the body is not valid JSON"


def test_a_batch_that_is_not_json_is_422(client, tokens):
    r = client.post("/v1/batches", content=b'{"batch_id": ',
                    headers={**bearer(tokens["vehicle"]), "Content-Type": "application/json"})
    assert r.status_code == 422 and r.json()["detail"] == "the body is not valid JSON"
