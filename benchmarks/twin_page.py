"""The page's scene-update time in Debian's headless Chromium (the paper's Figure 8 "update
of the 3D scene"), while a real take is replayed through the bus at 50 Hz.

    .venv/bin/python benchmarks/twin_page.py [--seconds 20] [--gloves 1] [--screenshot PNG]

scene update = apply one state to the scene graph + one renderer.render() call, timed in the
page with performance.now(). Chromium runs with --disable-gpu, so WebGL is SwiftShader (CPU):
a pessimistic stand-in for a GPU. Also printed: the frame interval and the sample → shown
lag (glove publish → state applied in the page, one host, one clock).
"""

from __future__ import annotations

import argparse
import asyncio
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from playwright.async_api import async_playwright
from twin_harness import VIEWER, pct, publish_samples, stack

from services.stack.browser import HEADLESS_ARGS, chromium_binary, screenshot
from shared.mqtt import hold

READY = "Boolean(window.greentwin && window.greentwin.applied)"
CHROMIUM = chromium_binary() or "/usr/bin/chromium"
ARGS = list(HEADLESS_ARGS)


def line(name: str, xs: list[float]) -> str:
    if not xs:
        return f"| {name} | 0 | – | – | – | – |"
    return (
        f"| {name} | {len(xs)} | {pct(xs, 50):.2f} | {pct(xs, 90):.2f} | {pct(xs, 99):.2f} "
        f"| {max(xs):.2f} |"
    )


async def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--gloves", type=int, default=1)
    ap.add_argument("--sync", action="store_true", help="read a pixel back after each render")
    ap.add_argument("--screenshot", type=Path, help="save the page as PNG at the end")
    args = ap.parse_args()
    with stack() as st:
        pub = st.bus("bench-glove", "glove_ingest")
        pub_task = asyncio.create_task(hold(pub))
        await pub.wait_connected()
        async with async_playwright() as p:
            browser = await p.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
            page = await browser.new_page(viewport={"width": 1200, "height": 700})
            query = "?sync=1" if args.sync else ""
            await page.goto(f"{st.url}/{query}#token={VIEWER}")
            # polled from here: the page's CSP forbids wait_for_function's eval
            while not await page.evaluate(READY):  # noqa: ASYNC110 (a page, not an Event)
                await asyncio.sleep(0.05)
            webgl = await page.evaluate("window.greentwin.webgl")
            renderer = await page.evaluate(
                "(() => { const g = document.createElement('canvas').getContext('webgl2');"
                " const e = g && g.getExtension('WEBGL_debug_renderer_info');"
                " return e ? g.getParameter(e.UNMASKED_RENDERER_WEBGL) : String(!!g); })()"
            )
            await page.evaluate(
                "(() => { const g = window.greentwin; g.sceneMs.length = 0; g.frameMs.length = 0;"
                " g.applyMs.length = 0; g.renderMs.length = 0; g.lagMs.length = 0; })()"
            )
            n = int(args.seconds * 50)
            await asyncio.gather(
                *(publish_samples(pub, n, glove=f"g{i + 1}") for i in range(args.gloves))
            )
            await asyncio.sleep(0.5)
            data = await page.evaluate(
                "(() => { const g = window.greentwin; return {scene: g.sceneMs, frame: g.frameMs,"
                " apply: g.applyMs, render: g.renderMs, lag: g.lagMs, applied: g.applied}; })()"
            )
            shot = None
            if args.screenshot is not None:  # the same helper as the tests (bounded, fallback)
                shot = await screenshot(page, args.screenshot)
            await browser.close()
        pub_task.cancel()
        await asyncio.gather(pub_task, return_exceptions=True)
    print(
        f"Chromium headless, WebGL={webgl} ({renderer}); {n} samples at 50 Hz, "
        f"{args.gloves} glove(s); sync={args.sync}; states applied: {len(data['scene'])}"
    )
    print()
    print("| page stage | n | p50 ms | p90 ms | p99 ms | max ms |")
    print("|---|---|---|---|---|---|")
    print(line("scene update (apply + render)", data["scene"]))
    print(line("  apply state to scene graph", data["apply"]))
    print(line("  renderer.render()", data["render"]))
    print(line("frame interval (rAF)", data["frame"]))
    print(line("sample published → shown in page", data["lag"]))
    if shot is not None:
        print(f"\nscreenshot: {args.screenshot} ({shot} capture)")


if __name__ == "__main__":
    asyncio.run(main())
