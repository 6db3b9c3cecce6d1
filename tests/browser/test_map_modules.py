"""The map page's ES modules as index.html loads them (no bundler): every module map.js needs is preloaded.

``app/map/static/index.html`` lists each module of map.js's import graph (and Leaflet's) as
``<link rel="modulepreload">`` so that the browser fetches them all at once instead of one level of
imports after another, and preloads ``/map/iso8608.json``. The list is kept by hand; these check it
against the imports in the files themselves, so that a new, renamed or dropped module fails here.
"""

from __future__ import annotations

import re
from html.parser import HTMLParser
from pathlib import Path

STATIC = Path(__file__).resolve().parents[2] / "app" / "map" / "static"
#: ``import ... from './x.js'`` / ``'../vendor/leaflet/x.js'`` (static imports only; the page has no others).
IMPORT = re.compile(r"""^\s*(?:import|export)\b[^'"]*?\bfrom\s*['"]([^'"]+)['"]|^\s*import\s*['"]([^'"]+)['"]""",
                    re.MULTILINE)


class _Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.links, self.scripts = [], []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "link":
            self.links.append(a)
        elif tag == "script":
            self.scripts.append(a)


def _page() -> _Links:
    p = _Links()
    p.feed((STATIC / "index.html").read_text(encoding="utf-8"))
    return p


def _url(spec: str, importer: str) -> str:
    """The URL path an import specifier of the module at URL path ``importer`` resolves to."""
    parts = importer.split("/")[:-1]
    for seg in spec.split("/"):
        if seg == "..":
            parts.pop()
        elif seg != ".":
            parts.append(seg)
    return "/".join(parts)


def _imports(url: str) -> set[str]:
    if not url.startswith("/map/static/"):
        return set()  # Leaflet's ESM build is one file
    text = (STATIC / url.removeprefix("/map/static/")).read_text(encoding="utf-8")
    return {_url(a or b, url) for a, b in IMPORT.findall(text)}


def _graph(root: str) -> set[str]:
    seen, todo = set(), [root]
    while todo:
        for dep in _imports(todo.pop()) - seen:
            seen.add(dep)
            todo.append(dep)
    return seen


def test_every_module_map_js_imports_is_preloaded_and_nothing_else():
    page = _page()
    (entry,) = [s["src"] for s in page.scripts if s.get("type") == "module"]
    assert entry == "/map/static/map.js"
    preloaded = [link["href"] for link in page.links if link.get("rel") == "modulepreload"]
    assert len(preloaded) == len(set(preloaded))
    needed = _graph(entry) - {entry}
    assert "/map/vendor/leaflet/leaflet-src.esm.js" in needed and "/map/static/layers.js" in needed
    assert set(preloaded) == needed


def test_every_module_in_static_is_used():
    used = _graph("/map/static/map.js") | {"/map/static/map.js"}
    files = {f"/map/static/{p.name}" for p in STATIC.glob("*.js")}
    assert files == {u for u in used if u.startswith("/map/static/")}


def test_the_class_table_is_preloaded_as_the_page_fetches_it():
    """A preload that differs from the fetch (mode, credentials) would be a second request: the browser
    test counts one (tests/browser/test_map_browser.py)."""
    (link,) = [link for link in _page().links if link.get("href") == "/map/iso8608.json"]
    assert link == {"rel": "preload", "href": "/map/iso8608.json", "as": "fetch", "crossorigin": "anonymous"}
    assert "fetch(TABLE_URL, { credentials: 'same-origin' })" in (STATIC / "iso8608.js").read_text(encoding="utf-8")
