"""The request guard: the caller is authenticated and the body bounded before the app reads a byte of it.

Plain ASGI (as ``app.ops.metrics.MetricsMiddleware``, for the same reason). FastAPI reads and
parses a route's JSON body before it resolves the route's dependencies, so a token checked by a
dependency alone comes after the whole body: an unauthenticated large post would be read, parsed and
held before its 401 (issue 9, ``benchmarks/bench_unauth_body.py``). Here, for every request that may carry a body:

1. the route is matched and, if it needs a token (``/v1`` and any route depending on
   ``app.deps.current_principal``), the ``Authorization`` header is checked: 401, and 403 if
   the route's role dependency (``require_admin``, ``require_vehicle``) refuses that role. The
   principal is left in the scope for the route's own dependency (one lookup a request);
2. the body is bounded: ``Content-Length`` first, then the bytes as they stream (chunked
   bodies), 413 past ``max_body_bytes`` for a batch route (whose router also caps the inflated
   size of a gzip body) and ``max_small_body_bytes`` for every other route;
3. a small JSON body is read here whole (bounded) and checked before FastAPI parses it: no
   ``Content-Encoding`` (415; only batches take gzip), a JSON media type (415), UTF-8 (415,
   ``app.json_body``), nested at most ``MAX_JSON_DEPTH`` levels (422); then it is handed on.

References: RFC 9110 sections 15.5.14 (413) and 15.5.16 (415); RFC 9457 (the problem documents).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from fastapi.routing import APIRoute
from sqlalchemy.exc import DBAPIError

from app.deps import (
    PRINCIPAL_SCOPE_KEY,
    current_principal,
    principal_from_header,
    require_admin,
    require_role,
    require_vehicle,
)
from app.json_body import require_shallow, require_utf8
from app.problems import Problem, database_problem, problem_response

if TYPE_CHECKING:
    from fastapi import FastAPI
    from fastapi.dependencies.models import Dependant
    from starlette.routing import BaseRoute
    from starlette.types import ASGIApp, Message, Receive, Scope, Send

#: Routes whose body is a measurement batch: the batch size limit, read and decoded by their router.
BATCH_ROUTES = frozenset({("POST", "/v1/batches"), ("POST", "/v1/window-batches")})
#: Methods whose requests this service never reads a body of (passed straight through).
_BODYLESS_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
_ROLE_OF_DEPENDENCY = {require_admin: "admin", require_vehicle: "vehicle"}


@dataclass(frozen=True)
class RouteRule:
    """What the guard checks for one route before its body."""

    authenticated: bool  # a token is needed
    role: str | None  # the one role admitted, None: any
    takes_json: bool  # the route has a JSON body parameter (parsed by FastAPI)
    batch: bool  # a batch body (the batch size limit, read by its router)


def _dependency_calls(dependant: Dependant) -> set[Callable[..., Any] | None]:
    calls: set[Callable[..., Any] | None]
    calls, todo = set(), [dependant]
    while todo:
        d = todo.pop()
        calls.add(d.call)
        todo.extend(d.dependencies)
    return calls


def route_rule(route: APIRoute) -> RouteRule:
    calls = _dependency_calls(route.dependant)
    roles = {role for dep, role in _ROLE_OF_DEPENDENCY.items() if dep in calls}
    return RouteRule(authenticated=route.path.startswith("/v1/") or current_principal in calls,
                     role=roles.pop() if len(roles) == 1 else None,
                     takes_json=route.body_field is not None,
                     batch=any((m, route.path) in BATCH_ROUTES for m in route.methods or ()))


def api_routes(routes: Iterable[BaseRoute]) -> Iterator[APIRoute]:
    """The app's ``APIRoute``s. FastAPI >= 0.16x keeps an included router as one lazy entry holding the
    router (``original_router``); earlier versions copy its routes in. This app's routers carry their
    prefix themselves (``APIRouter(prefix=...)``), so a route's own path is its full path either way.
    """
    for r in routes:
        if isinstance(r, APIRoute):
            yield r
        elif (included := getattr(r, "original_router", None)) is not None:  # (a private FastAPI class)
            yield from api_routes(included.routes)


def allowed_methods(app: FastAPI, path: str) -> list[str]:
    """Every method the app's routes answer at ``path`` (Starlette's 405 names only the first route's)."""
    methods: set[str] = set()
    for route in api_routes(app.router.routes):
        if route.path_regex.match(path):
            methods |= set(route.methods or ())
    return sorted(methods)


def route_rules(routes: Iterable[BaseRoute]) -> list[tuple[APIRoute, RouteRule]]:
    return [(r, route_rule(r)) for r in api_routes(routes)]


def _is_json_media_type(content_type: str) -> bool:
    media = content_type.split(";")[0].strip().lower()
    return media == "application/json" or (media.startswith("application/") and media.endswith("+json"))


def _charset(content_type: str) -> str | None:
    for param in content_type.split(";")[1:]:
        name, _, value = param.partition("=")
        if name.strip().lower() == "charset":
            return value.strip().strip('"').lower()
    return None


def declared_length(headers: dict[bytes, bytes], limit_bytes: int) -> int | None:
    """The ``Content-Length`` (None without one); 400 if malformed, 413 past ``limit_bytes``."""
    raw = headers.get(b"content-length")
    if raw is None:
        return None
    if not raw.strip().isdigit():
        raise Problem(400, "Content-Length must be a decimal number of bytes")
    n = int(raw)
    if n > limit_bytes:
        raise Problem(413, f"the body is larger than {limit_bytes} bytes")
    return n


def counting_receive(receive: Receive, limit_bytes: int) -> Receive:
    """``receive`` that raises 413 as soon as the body streamed past ``limit_bytes`` (chunked bodies)."""
    seen_bytes = 0

    async def receive_counted() -> Message:
        nonlocal seen_bytes
        message = await receive()
        if message["type"] == "http.request":
            seen_bytes += len(message.get("body", b""))
            if seen_bytes > limit_bytes:
                raise Problem(413, f"the body is larger than {limit_bytes} bytes")
        return message

    return receive_counted


async def read_bounded(receive: Receive, limit_bytes: int) -> bytes:
    """The whole body, 413 as soon as it passes ``limit_bytes``."""
    body = bytearray()
    while True:
        message = await receive()
        if message["type"] == "http.disconnect":
            raise Problem(400, "the client went away before the body was complete")
        body += message.get("body", b"")
        if len(body) > limit_bytes:
            raise Problem(413, f"the body is larger than {limit_bytes} bytes")
        if not message.get("more_body", False):
            return bytes(body)


def replaying_receive(body: bytes, receive: Receive) -> Receive:
    """``receive`` that hands over ``body`` (already read) once, then what the client sends next (disconnect)."""
    pending: list[Message] = [{"type": "http.request", "body": body, "more_body": False}]

    async def receive_replayed() -> Message:
        return pending.pop() if pending else await receive()

    return receive_replayed


def check_small_json(headers: dict[bytes, bytes], body: bytes) -> None:
    """A small route's JSON body before FastAPI parses it: 415 (encoding, media type, not UTF-8), 422 (depth)."""
    encoding = headers.get(b"content-encoding", b"identity").decode("latin-1").strip().lower()
    if encoding not in ("identity", ""):
        raise Problem(415, f"Content-Encoding {encoding!r} is not supported here (only batches take gzip)")
    content_type = headers.get(b"content-type", b"").decode("latin-1")
    if content_type and not _is_json_media_type(content_type):
        raise Problem(415, f"Content-Type must be application/json, {content_type.split(';')[0]!r} was given")
    charset = _charset(content_type)
    if charset not in (None, "utf-8", "utf8"):
        raise Problem(415, f"JSON bodies must be UTF-8 (RFC 8259 section 8.1); charset={charset} was given")
    require_utf8(body)
    require_shallow(body)


class RequestGuard:
    """Authenticate, then bound and check the body, before the app reads it (see the module docstring)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app
        # from the app's routes, on first use: (method, path) of routes without parameters, and the others
        self._exact: dict[tuple[str, str], RouteRule] | None = None
        self._patterned: list[tuple[str, re.Pattern[str], RouteRule]] = []

    def _index(self, routes: Iterable[BaseRoute]) -> dict[tuple[str, str], RouteRule]:
        exact: dict[tuple[str, str], RouteRule] = {}
        patterned: list[tuple[str, re.Pattern[str], RouteRule]] = []
        for route, rule in route_rules(routes):
            for method in route.methods or ():
                if route.param_convertors:
                    patterned.append((method, route.path_regex, rule))
                else:
                    exact[(method, route.path)] = rule
        self._exact, self._patterned = exact, patterned
        return exact

    def _match(self, scope: Scope) -> RouteRule | None:
        """The rule of the route that will answer (a dict lookup for a fixed path, e.g. POST /v1/batches)."""
        exact = self._exact
        if exact is None:
            exact = self._index(scope["app"].router.routes)
        method, path = scope["method"], scope["path"]
        root_path = scope.get("root_path", "")
        if root_path and path.startswith(root_path):  # behind a proxy's prefix: routes match without it
            path = path[len(root_path):] or "/"
        rule = exact.get((method, path))
        if rule is not None:
            return rule
        for route_method, regex, rule in self._patterned:
            if route_method == method and regex.match(path):
                return rule
        return None  # not ours (404, 405 or a mount): the app answers without reading a body

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] in _BODYLESS_METHODS:
            await self.app(scope, receive, send)
            return
        rule = self._match(scope)
        if rule is None:
            await self.app(scope, receive, send)
            return
        state = scope["app"].state
        headers = dict(scope["headers"])  # ASGI: lower-cased names
        try:
            if rule.authenticated:
                principal = await principal_from_header(state, headers.get(b"authorization", b"").decode("latin-1"))
                if rule.role is not None:
                    require_role(principal, rule.role)
                scope[PRINCIPAL_SCOPE_KEY] = principal
            settings = state.settings
            limit_bytes = settings.max_body_bytes if rule.batch else settings.max_small_body_bytes
            declared_length(headers, limit_bytes)
            if rule.batch:  # streamed by its router (gzip inflated there under the same cap)
                receive = counting_receive(receive, limit_bytes)
            else:
                body = await read_bounded(receive, limit_bytes)
                if rule.takes_json and body:
                    check_small_json(headers, body)
                receive = replaying_receive(body, receive)
        except Problem as exc:
            response = problem_response(exc.status, exc.detail, title=exc.title, type_=exc.type, errors=exc.errors,
                                        headers=exc.headers)
            await response(scope, receive, send)
            return
        except DBAPIError as exc:  # the token lookup: the app's handlers never see a middleware's errors
            await database_problem(state, exc)(scope, receive, send)
            return
        await self.app(scope, receive, send)
