"""How greentwin opens its own 3D page in headless Chromium (tests, benchmarks, experiments).

Debian's Chromium, never a downloaded browser. Without the background-networking flags Chromium
keeps trying to reach Google's hosts, which a closed network refuses many times a second.

`screenshot()` saves a picture of the page the same way everywhere. Playwright's own
`page.screenshot` runs scripts in the page first (caret, animations, and it waits for the web
fonts to be ready), each a task on the page's main thread; on a machine at load ~15 with the
page rendering WebGL in software that timed out at its 30 s where a raw capture of the
compositor's frame worked at once. So: Playwright's capture with animations off and the caret
left as it is, under a timeout that grows with the load (bounded); if it times out, Chrome's
own `Page.captureScreenshot` over CDP (no script in the page, no font wait); the pair retried
once. Playwright is imported only inside (the experiment imports this module without it).
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import os
import shutil
from pathlib import Path
from typing import Any, Literal

HEADLESS_ARGS: tuple[str, ...] = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
)
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
Capture = Literal["playwright", "cdp"]


class ScreenshotError(RuntimeError):
    """Neither capture worked within its bounded time."""


def chromium_binary() -> str | None:
    """Debian's Chromium, wherever PATH has it."""
    return next((p for p in map(shutil.which, ("chromium", "chromium-browser")) if p), None)


def load_factor(max_factor: float = 3.0) -> float:
    """The 1-minute load per core, clipped to 1…max_factor (what a timeout is stretched by)."""
    try:
        per_core = os.getloadavg()[0] / (os.cpu_count() or 1)
    except OSError:
        return 1.0
    return max(1.0, min(max_factor, per_core))


async def _cdp_capture(page: Any) -> bytes:
    session = await page.context.new_cdp_session(page)
    try:
        reply = await session.send(
            "Page.captureScreenshot", {"format": "png", "captureBeyondViewport": False}
        )
    finally:
        with contextlib.suppress(Exception):  # the page may be gone; the picture is what counts
            await session.detach()
    return base64.b64decode(reply["data"])


async def screenshot(
    page: Any, path: str | Path, *, timeout_s: float | None = None, rounds: int = 2
) -> Capture:
    """A PNG of `page` at `path`; returns which capture took it.

    Each try is bounded by `timeout_s` (default 10 s × the load per core, 1–3×): at most
    `rounds` × 2 tries, so the whole call is bounded too. Raises ScreenshotError.
    """
    from playwright.async_api import Error as PlaywrightError
    from playwright.async_api import TimeoutError as PlaywrightTimeout

    limit = timeout_s if timeout_s is not None else 10.0 * load_factor()
    out = Path(path)
    failures: list[str] = []
    for _ in range(max(1, rounds)):
        try:
            await page.screenshot(
                path=str(out), timeout=limit * 1e3, animations="disabled", caret="initial"
            )
            return "playwright"
        except PlaywrightTimeout as exc:
            failures.append(f"playwright: {str(exc).splitlines()[0]}")
        try:
            async with asyncio.timeout(limit):
                data = await _cdp_capture(page)
        except (TimeoutError, PlaywrightError) as exc:
            failures.append(
                f"cdp: {type(exc).__name__} {str(exc).splitlines()[0] if str(exc) else ''}"
            )
            continue
        if not data.startswith(PNG_MAGIC):
            failures.append("cdp: not a PNG")
            continue
        await asyncio.to_thread(out.write_bytes, data)
        return "cdp"
    raise ScreenshotError(f"no screenshot within {limit:.0f} s per try: " + "; ".join(failures))
