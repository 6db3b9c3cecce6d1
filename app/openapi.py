"""The published OpenAPI document, made true to what is sent: every error as ``application/problem+json``.

FastAPI documents what a route declares: its model's JSON for success, an
``HTTPValidationError`` JSON for 422, nothing for the statuses the app raises
itself. Every error of this API is an RFC 9457 problem document
(``app.problems``), so the rules here, applied to every operation, document:

* the statuses each operation can answer from its shape: 401 where a token is
  needed and 403 where one role is (``app.guard.route_rule``), 422 where it has parameters or a
  body, 404 where it has path parameters, 400/413/415 where it takes a body;
* every error response (4xx, 5xx) but one a route declares a model for as ``application/problem+json`` with the
  ``Problem`` schema (RFC 9457 section 3.1 members and the ``errors`` list of
  field paths, api-v1.md);
* ``security: []`` on the operations open without a token (api-v1.md), the
  bearer scheme on the others.

The success media types come from each route's ``response_class`` (``/metrics``:
Prometheus text, ``/map``: HTML) and, for the static files of the map (mounts,
which FastAPI leaves out), from the files themselves; the batch body from ``BatchIn`` (its router
reads the body itself, so FastAPI does not see it).
"""

from __future__ import annotations

from mimetypes import guess_type
from pathlib import Path
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from starlette.routing import Mount
from starlette.staticfiles import StaticFiles

from app.guard import RouteRule, api_routes, route_rule
from app.problems import PROBLEM_JSON

#: RFC 9457 section 3.1, and the ``errors`` list of api-v1.md (each bad field by its JSON path).
PROBLEM_SCHEMA = {
    "title": "Problem",
    "description": "An RFC 9457 problem document: every error of this API.",
    "type": "object",
    "required": ["type", "title", "status", "detail"],
    "properties": {
        "type": {"type": "string", "description": "A URI reference naming the problem type (about:blank)"},
        "title": {"type": "string", "description": "The status's short summary"},
        "status": {"type": "integer", "minimum": 400, "maximum": 599, "description": "The HTTP status code"},
        "detail": {"type": "string", "description": "What went wrong with this request"},
        "errors": {"type": "array", "description": "For 422: every bad field, by its JSON path",
                   "items": {"type": "object", "required": ["path", "message"],
                             "properties": {"path": {"type": "string", "examples": ["$.corners.FL.deflection_m[3]"]},
                                            "message": {"type": "string"}}}},
    },
}
PROBLEM_REF = {"$ref": "#/components/schemas/Problem"}
#: What each error status means here (the description of a documented response).
ERROR_DESCRIPTIONS = {
    400: "Malformed request (bad Content-Length, corrupt gzip, a body cut short)",
    401: "No bearer token, or an unknown or revoked one",
    403: "The token's role may not make this call",
    404: "No such resource (or not the caller's)",
    409: "Conflicts with the stored state",
    413: "The body is over the size limit (checked before it is read whole)",
    415: "Unsupported Content-Type, Content-Encoding or charset (JSON bodies are UTF-8)",
    422: "Invalid input: every bad field named by its JSON path",
    503: "Not ready",
}
_WWW_AUTHENTICATE = {"WWW-Authenticate": {"description": "Bearer", "schema": {"type": "string"}}}


def _error_statuses(operation: dict[str, Any], rule: RouteRule | None) -> set[int]:
    """The error statuses an operation can answer, from its shape."""
    params = operation.get("parameters", [])
    out: set[int] = set()
    if rule is not None and rule.authenticated:
        out.add(401)
    if rule is not None and rule.role is not None:  # a role checked in the handler declares its 403 there
        out.add(403)
    if params or "requestBody" in operation:
        out.add(422)
    if any(p.get("in") == "path" for p in params):
        out.add(404)
    if "requestBody" in operation:
        out |= {400, 413, 415}
    return out


def _problem_response(status: int, existing: dict[str, Any] | None) -> dict[str, Any]:
    description = (existing or {}).get("description") or ERROR_DESCRIPTIONS.get(status, "Error")
    if description in ("Successful Response", "Validation Error", "Additional Response"):
        description = ERROR_DESCRIPTIONS.get(status, description)
    out = {"description": description, "content": {PROBLEM_JSON: {"schema": PROBLEM_REF}}}
    if status == 401:
        out["headers"] = _WWW_AUTHENTICATE
    return out


def _declares_own_model(response: dict[str, Any]) -> bool:
    """A route's ``responses={503: {"model": X}}``: an error whose body is not a problem (``/readyz``)."""
    for media in response.get("content", {}).values():
        ref = media.get("schema", {}).get("$ref", "")
        if ref and not ref.endswith("/HTTPValidationError"):
            return True
    return False


def make_true(schema: dict[str, Any], app: FastAPI) -> dict[str, Any]:
    """``schema`` (FastAPI's) with the rules of the module docstring applied to every operation."""
    rules = {}
    for route in api_routes(app.routes):
        for method in route.methods or ():
            rules[(route.path_format, method.lower())] = route_rule(route)
    for path, item in schema.get("paths", {}).items():
        for method, operation in item.items():
            if not isinstance(operation, dict) or "responses" not in operation:
                continue
            rule = rules.get((path, method))
            responses = operation["responses"]
            for status in _error_statuses(operation, rule):
                responses.setdefault(str(status), {})
            for code in list(responses):
                if code[0] in "45" and not _declares_own_model(responses[code]):
                    responses[code] = _problem_response(int(code), responses[code])
            if rule is None or not rule.authenticated:
                operation["security"] = []  # open without a token (api-v1.md)
    components = schema.setdefault("components", {})
    components.setdefault("schemas", {})["Problem"] = PROBLEM_SCHEMA
    for unused in ("HTTPValidationError", "ValidationError"):  # FastAPI's 422 body: never sent here
        components["schemas"].pop(unused, None)
    components["securitySchemes"] = {"bearer": {"type": "http", "scheme": "bearer"}}
    schema["security"] = [{"bearer": []}]
    return schema


def static_operations(app: FastAPI) -> dict[str, Any]:
    """A ``GET`` path item per static mount (the map's HTML, JS, CSS, images): FastAPI leaves mounts out.

    ``file_path`` is one of the files there (an enum, so that a client and schemathesis know them); the
    200 lists their media types as Starlette's ``FileResponse`` sends them (``mimetypes``, else
    application/octet-stream).
    """
    items = {}
    for route in app.routes:
        files_app = getattr(route, "app", None)
        if not isinstance(route, Mount) or not isinstance(files_app, StaticFiles) or not files_app.directory:
            continue
        assert route.name is not None, f"the static mount {route.path} has no name (its operationId)"
        root = Path(files_app.directory)
        files = sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file()) if root.is_dir() else []
        # Starlette's FileResponse: mimetypes' guess, else application/octet-stream (text/plain before 0.4x)
        media = sorted({guess_type(f)[0] or "application/octet-stream" for f in files}) or ["application/octet-stream"]
        parameter_schema = {"type": "string", **({"enum": files} if files else {})}
        responses = {"200": {"description": "The file",
                             "content": {m: {"schema": {"type": "string", "format": "binary"}} for m in media}},
                     "404": {}}
        if type(files_app) is not StaticFiles:  # the vendor files' own class: 503 while node_modules is missing
            responses["503"] = {"description": "The map's browser libraries are not installed (run make)"}
        items[f"{route.path}/{{file_path}}"] = {"get": {
            "summary": f"A file of {route.path}", "operationId": f"static_{route.name.replace('-', '_')}",
            "tags": ["map"], "security": [],
            "parameters": [{"name": "file_path", "in": "path", "required": True, "schema": parameter_schema}],
            "responses": responses}}
    return items


def build_openapi(app: FastAPI) -> dict[str, Any]:
    """The whole document: FastAPI's, the batch body (``BatchIn``), the static files, then :func:`make_true`."""
    from app.contract.schemas import BatchIn

    schema = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
    comps = schema.setdefault("components", {}).setdefault("schemas", {})
    full = BatchIn.model_json_schema(ref_template="#/components/schemas/{model}")
    comps.update(full.pop("$defs", {}))
    comps["BatchIn"] = full
    body = schema["paths"]["/v1/batches"]["post"]["requestBody"]["content"]["application/json"]
    body["schema"] = {"$ref": "#/components/schemas/BatchIn"}
    schema["paths"].update(static_operations(app))
    return make_true(schema, app)
