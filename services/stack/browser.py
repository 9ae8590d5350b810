"""How greentwin opens its own 3D page in headless Chromium (tests, benchmarks, experiments).

Debian's Chromium, never a downloaded browser. Without the background-networking flags Chromium
keeps trying to reach Google's hosts, which a closed network refuses many times a second.
"""

from __future__ import annotations

import shutil

HEADLESS_ARGS: tuple[str, ...] = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
)


def chromium_binary() -> str | None:
    """Debian's Chromium, wherever PATH has it."""
    return next((p for p in map(shutil.which, ("chromium", "chromium-browser")) if p), None)
