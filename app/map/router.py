"""HTTP edge of the map page: ``/map``, its open config, the caller's session, and the static files.

The page is plain ES modules (``app/map/static``), no build step. Leaflet comes
from the npm registry at set-up (``make`` runs ``npm ci`` from the committed
``package-lock.json`` into ``node_modules/``) and is served from there at
``/map/vendor/leaflet/``; nothing is fetched from a CDN. Without
``node_modules`` the page answers 503 with a problem document saying to run
``make``, and the rest of the service is unaffected.

Open without a token (the v1 contract): ``/map``, the static files and
``/map/iso8608.json`` (ISO 8608's class table, made from ``estimator.iso8608``:
the page draws its bands, legend and filters from it and keeps no copy). The
page's data calls (``/v1/...``, ``/map/session``, ``/map/config.json``) carry
the bearer token, which the page takes from the URL fragment or a form and keeps
in ``sessionStorage`` (``docs/map.md``). The config needs a token because the
tile URL it names may carry the tile server's key (``?apikey=``); a user and
password in it (``https://user:pw@host/...``) are never served at all.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit, urlunsplit

from fastapi import APIRouter, FastAPI, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, Field

from app.deps import ReaderDep, SessionDep
from app.map.service import iso8608_table, segment_extent
from app.problems import problem_response

if TYPE_CHECKING:
    from starlette.types import Receive, Scope, Send

ROOT = Path(__file__).resolve().parents[2]
STATIC_DIR = Path(__file__).resolve().parent / "static"
#: Where ``npm ci`` puts node_modules in a checkout (``ROADAHEAD_NODE_MODULES_DIR`` overrides it: an image).
DEFAULT_NODE_MODULES = ROOT / "node_modules"
#: The page pages through ``GET /v1/segments`` with the contract's largest page.
SEGMENTS_PAGE_LIMIT = 10000
#: Beyond this many segments in view the page stops loading and asks to zoom in (a browser's SVG limit).
MAX_SEGMENTS_DRAWN = 50000
#: The page pages through ``GET /v1/events`` with the contract's largest page.
EVENTS_PAGE_LIMIT = 10000
#: Beyond this many road events in view the page stops loading them (each is a DOM element: a marker).
MAX_EVENTS_DRAWN = 20000

router = APIRouter(tags=["map"])


def leaflet_dist(node_modules_dir: str | Path | None = None) -> Path:
    """Leaflet's distribution files as ``npm ci`` installs them (package-lock.json pins the version)."""
    return Path(node_modules_dir or DEFAULT_NODE_MODULES) / "leaflet" / "dist"


def leaflet_installed(node_modules_dir: str | Path | None = None) -> bool:
    dist = leaflet_dist(node_modules_dir)
    return (dist / "leaflet-src.esm.js").is_file() and (dist / "leaflet.css").is_file()


#: Leaflet's default ``subdomains`` (what ``{s}`` in a tile URL stands for).
TILE_SUBDOMAINS = ("a", "b", "c")


def _tile_source(tile_url: str | None) -> str:
    """The CSP source(s) of the tile template's origin; '' without tiles.

    ``{s}`` as the leftmost label of the host (``https://{s}.tile.example.org/...``) becomes the
    wildcard ``*.tile.example.org``, the only place CSP allows one. ``{s}`` anywhere else in the host
    (``tile-{s}.example.org``) cannot be a wildcard: the three hosts of Leaflet's default subdomains
    a, b, c are listed instead. A host with any other template is not allowed at all ('').
    """
    if not tile_url:
        return ""
    parts = urlsplit(tile_url)
    if parts.scheme not in ("http", "https") or not parts.netloc:
        return ""
    host = parts.netloc.rsplit("@", 1)[-1]  # never a user:password into the header
    if host.startswith("{s}.") and "{" not in host[4:]:
        hosts = ["*" + host[3:]]
    elif "{s}" in host:
        hosts = [host.replace("{s}", sub) for sub in TILE_SUBDOMAINS]
    else:
        hosts = [host]
    if any("{" in h or "}" in h or "*" in h[1:] or " " in h or ";" in h for h in hosts):
        return ""
    return " ".join(f"{parts.scheme}://{h}" for h in hosts)


def content_security_policy(tile_url: str | None) -> str:
    """Everything from this origin only (plus the tile server's images when one is configured)."""
    tiles = _tile_source(tile_url)
    img = "'self' data: blob:" + (f" {tiles}" if tiles else "")
    return ("default-src 'self'; script-src 'self'; style-src 'self'; "
            f"img-src {img}; connect-src 'self'; font-src 'self'; object-src 'none'; base-uri 'none'; "
            "frame-ancestors 'none'; form-action 'none'")


@router.get("/map", response_class=HTMLResponse, include_in_schema=True,
            responses={503: {"description": "the browser libraries are not installed (run make)"}})
def map_page(request: Request) -> Response:
    """The fleet engineers' map (HTML). Open; its data calls carry a bearer token."""
    if not leaflet_installed(request.app.state.settings.node_modules_dir):
        return problem_response(
            503, "the map's browser libraries are not installed: node_modules/leaflet is missing. "
                 "Run `make` in the repository (it runs `npm ci` from package-lock.json), then reload.",
            title="Map not installed")
    html = (STATIC_DIR / "index.html").read_text(encoding="utf-8")
    tile_url = request.app.state.settings.tile_url
    return HTMLResponse(html, headers={"Content-Security-Policy": content_security_policy(tile_url),
                                       "Cache-Control": "no-cache", "Referrer-Policy": "no-referrer",
                                       "X-Content-Type-Options": "nosniff"})


@router.get("/map/", include_in_schema=False)
def map_page_slash() -> RedirectResponse:
    return RedirectResponse("/map", status_code=307)


def public_tile_url(tile_url: str | None) -> str | None:
    """The tile template without its userinfo (``user:password@``): what a browser may be given.

    A key in the query stays (the page must send it to the tile server); the config is served to a token
    holder only. None without tiles.
    """
    if not tile_url:
        return None
    parts = urlsplit(tile_url)
    if "@" not in parts.netloc:
        return tile_url
    return urlunsplit(parts._replace(netloc=parts.netloc.rsplit("@", 1)[-1]))


@router.get("/map/config.json", responses={401: {}})
def map_config(request: Request, _p: ReaderDep) -> dict[str, Any]:
    """The tile layer (null: none) and the paging of segments and events. Any token (the tile URL may carry a key)."""
    return {"tile_url": public_tile_url(request.app.state.settings.tile_url), "tile_max_zoom": 19,
            "segments_page_limit": SEGMENTS_PAGE_LIMIT, "max_segments_drawn": MAX_SEGMENTS_DRAWN,
            "events_page_limit": EVENTS_PAGE_LIMIT, "max_events_drawn": MAX_EVENTS_DRAWN, "api": "/v1"}


class Iso8608Class(BaseModel):
    """One ISO 8608 road class: ``lower_gd_n0_m3 <= Gd(n0) < upper_gd_n0_m3``. [m^3]"""

    letter: str = Field(examples=["C"])
    lower_gd_n0_m3: float = Field(description="A: 0 (ISO 8608 gives no lower limit)")
    mean_gd_n0_m3: float = Field(description="the geometric mean of the limits")
    upper_gd_n0_m3: float | None = Field(description="H: null (ISO 8608 gives no upper limit)")


class Iso8608Table(BaseModel):
    """ISO 8608's classification: ``Gd(n) = Gd(n0) (n / n0)^-waviness``, classes A-H by ``Gd(n0)``."""

    n0_cycles_per_m: float = Field(description="the reference spatial frequency n0 [cycles/m]")
    waviness: float = Field(description="the waviness w of the classification [-]")
    band_cycles_per_m: list[float] = Field(min_length=2, max_length=2,
                                           description="the classification band [n_min, n_max] [cycles/m]")
    classes: list[Iso8608Class] = Field(description="A (smoothest) to H (roughest)")


@router.get("/map/iso8608.json", response_model=Iso8608Table)
def map_iso8608() -> dict[str, Any]:
    """ISO 8608's class table (``estimator.iso8608``), the one the page draws. Open: it holds nothing private."""
    return iso8608_table()


@router.get("/map/session")
def map_session(session: SessionDep, principal: ReaderDep) -> dict[str, Any]:
    """The caller's role and the bbox of all segment centres (``null`` with none): where the page opens.

    Any token; the page calls it first, so a bad token is asked for again before anything else.
    """
    return {"role": principal.role, **segment_extent(session=session)}


class _VendorFiles(StaticFiles):
    """Static files from node_modules: a 503 problem (run ``make``), not a 500, while it is not installed."""

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        assert self.directory is not None  # made with a directory (mount_map_static), never packages
        if scope["type"] == "http" and not Path(self.directory).is_dir():
            response = problem_response(503, "the map's browser libraries (node_modules/leaflet) are not installed: "
                                             "run `make` (npm ci from package-lock.json)", title="Map not installed")
            await response(scope, receive, send)
            return
        await super().__call__(scope, receive, send)


def mount_static(app: FastAPI, node_modules_dir: str | Path | None = None) -> None:
    """``/map/static`` (our files) and ``/map/vendor/leaflet`` (Leaflet's ``dist/`` from node_modules)."""
    app.mount("/map/static", StaticFiles(directory=STATIC_DIR), name="map-static")
    app.mount("/map/vendor/leaflet", _VendorFiles(directory=leaflet_dist(node_modules_dir), check_dir=False),
              name="map-leaflet")
