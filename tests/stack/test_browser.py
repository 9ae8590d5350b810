"""The screenshot helper (services/stack/browser.py) in Debian's headless Chromium: Playwright's
capture when it works; when it cannot finish (here: a web font that never loads, which
Playwright waits for, as it waits on a loaded page's busy main thread), the raw CDP capture,
within the bounded time."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path
from typing import Any

import pytest

from services.stack.browser import (
    HEADLESS_ARGS,
    PNG_MAGIC,
    ScreenshotError,
    chromium_binary,
    load_factor,
    screenshot,
)

playwright_api = pytest.importorskip("playwright.async_api")
CHROMIUM = chromium_binary() or "/usr/bin/chromium"
if not Path(CHROMIUM).exists():
    pytest.skip("Debian's chromium is not installed", allow_module_level=True)

PAGE = (
    "<style>@font-face{font-family:Never;src:url(/never.woff2)}"
    "h1{font-family:%s}</style><body style='background:#3a7'><h1>greentwin</h1></body>"
)


async def _open(p: Any, font: str, held: list[Any]) -> tuple[Any, Any]:
    browser = await p.chromium.launch(executable_path=CHROMIUM, args=list(HEADLESS_ARGS))
    page = await browser.new_page(viewport={"width": 320, "height": 200})
    await page.route("**/never.woff2", held.append)  # never answered: the font never loads
    await page.route(
        "http://page.test/",
        lambda route: route.fulfill(content_type="text/html", body=PAGE % font),
    )
    await page.goto("http://page.test/", wait_until="domcontentloaded")
    return browser, page


async def test_playwright_capture_when_it_works(tmp_path: Path) -> None:
    held: list[Any] = []
    async with playwright_api.async_playwright() as p:
        browser, page = await _open(p, "sans-serif", held)
        try:
            out = tmp_path / "ok.png"
            assert await screenshot(page, out, timeout_s=30) == "playwright"
            assert out.read_bytes().startswith(PNG_MAGIC)
        finally:
            await browser.close()


async def test_raw_capture_when_playwrights_cannot_finish(tmp_path: Path) -> None:
    held: list[Any] = []
    async with playwright_api.async_playwright() as p:
        browser, page = await _open(p, "Never", held)
        try:
            for _ in range(200):  # the page asks for the font once it lays the text out
                if held:
                    break
                await asyncio.sleep(0.05)
            assert held, "the page asked for the font"
            out = tmp_path / "fallback.png"
            t0 = time.monotonic()
            assert await screenshot(page, out, timeout_s=2) == "cdp"
            assert time.monotonic() - t0 < 60  # bounded (loose: a loaded machine)
            data = out.read_bytes()
            assert data.startswith(PNG_MAGIC) and len(data) > 500
        finally:
            await browser.close()


async def test_a_closed_page_is_an_error_not_a_hang(tmp_path: Path) -> None:
    held: list[Any] = []
    async with playwright_api.async_playwright() as p:
        browser, page = await _open(p, "sans-serif", held)
        await page.close()
        with pytest.raises((ScreenshotError, playwright_api.Error)):
            await screenshot(page, tmp_path / "x.png", timeout_s=2)
        await browser.close()


def test_timeouts_stretch_with_the_load_but_stay_bounded() -> None:
    assert 1.0 <= load_factor() <= 3.0
    assert load_factor(max_factor=1.0) == 1.0
