"""``/docs`` and ``/redoc`` without internet: every asset they reference is served by the
supervisor itself, and Swagger UI renders in headless Chromium with every request to
another host blocked."""

from __future__ import annotations

import os
import re
from pathlib import Path
from urllib.parse import urlsplit

import httpx
import pytest

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]


def _assets(html: str) -> list[str]:
    return re.findall(r"""(?:src|href)\s*=\s*["']([^"']+)["']""", html)


@pytest.mark.parametrize("page", ["/docs", "/redoc"])
def test_docs_reference_only_local_assets(client: httpx.Client, page: str) -> None:
    r = client.get(page)
    assert r.status_code == 200
    urls = _assets(r.text)
    assert urls, "no assets referenced"
    kinds = set()
    for url in urls:
        parts = urlsplit(url)
        assert not parts.scheme and not parts.netloc, f"{page} loads {url} from another host"
        got = client.get(url)
        assert got.status_code == 200, url
        ctype = got.headers["content-type"]
        if url.endswith(".js"):
            assert "javascript" in ctype and len(got.content) > 100_000, url
            kinds.add("js")
        elif url.endswith(".css"):
            assert ctype.startswith("text/css") and len(got.content) > 10_000, url
            kinds.add("css")
    assert "js" in kinds and (page == "/redoc" or "css" in kinds)
    assert "cdn" not in r.text.lower()


@pytest.mark.browser
@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason=f"no chromium at {CHROMIUM}")
def test_swagger_ui_renders_offline(client: httpx.Client, tmp_path: Path) -> None:
    sync_api = pytest.importorskip("playwright.sync_api")
    base = str(client.base_url).rstrip("/")
    outside: list[str] = []

    def only_local(route, request) -> None:  # type: ignore[no-untyped-def]
        if request.url.startswith(base):
            route.continue_()
        else:
            outside.append(request.url)
            route.abort()

    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 900})
            page.route("**/*", only_local)
            page.goto(f"{base}/docs")
            page.wait_for_selector(".swagger-ui .opblock", timeout=60_000)
            assert page.locator(".swagger-ui .opblock").count() >= 5
            assert "Roombots supervisor" in page.locator(".swagger-ui .title").inner_text()
            shot = Path(os.environ.get("ROOMBOTS_DOCS_SCREENSHOT", tmp_path / "docs.png"))
            page.screenshot(path=str(shot))
            assert shot.stat().st_size > 10_000
        finally:
            browser.close()
    assert outside == [], f"the page asked other hosts: {outside}"
