"""/docs and /redoc work with no network (issue 14, item 5): the pages reference only this
server's own URLs (Swagger UI and ReDoc served from the fastapi-offline package, not a CDN),
and each of them answers 200, as does the dashboard's "API docs" link."""

from __future__ import annotations

import re
from html.parser import HTMLParser

import pytest


class _Refs(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.refs: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.refs += [v for k, v in attrs if k in ("src", "href") and v]


def _refs(html: str) -> list[str]:
    """Every URL a page loads: src and href attributes, and the quoted URLs its scripts set
    (Swagger UI's `url: '/openapi.json'`, ReDoc's spec-url)."""
    parser = _Refs()
    parser.feed(html)
    quoted = re.findall(r"""(?:url|spec-url)['"]?\s*[:=]\s*['"]([^'"]+)['"]""", html)
    return parser.refs + quoted


@pytest.mark.parametrize("page", ["/docs", "/redoc"])
def test_api_docs_load_nothing_from_outside(api, page):
    r = api.get(page)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    refs = _refs(r.text)
    assert "/openapi.json" in refs
    assert any(ref.endswith(".js") for ref in refs), refs  # Swagger UI's or ReDoc's bundle
    for ref in refs:
        assert ref.startswith("/") and not ref.startswith("//"), f"{page} loads {ref}"
        got = api.get(ref)
        assert got.status_code == 200, f"{page}: {ref} answered {got.status_code}"
        assert got.content, ref
    assert re.search(r"https?://", r.text) is None, r.text  # no absolute URL at all


def test_the_dashboards_api_docs_link_is_local(api):
    index = api.get("/").text
    assert 'href="/docs">API docs<' in index
    assert api.get("/docs").status_code == 200
