"""What the page needs besides itself: without three.js it says what is missing (and the twin
logs it at start-up); the latency chart's scale follows the bulk of its values."""

from __future__ import annotations

import json
import logging
import shutil
import subprocess
from pathlib import Path

import httpx
import pytest
from fastapi import FastAPI

from services.twin_state.api.routes.page import WEB_DIR, router_for


async def test_without_three_js_the_page_and_the_log_say_what_is_missing(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    web = tmp_path / "web"  # the page, as `pip install -e .` alone leaves it: no node_modules
    web.mkdir()
    for name in ("index.html", "twin.js", "chart.js", "twin.css"):
        shutil.copy(WEB_DIR / name, web / name)
    app = FastAPI()
    with caplog.at_level(logging.WARNING):
        app.include_router(router_for(web))
    assert any("three.js is not installed" in r.getMessage() for r in caplog.records)
    transport = httpx.ASGITransport(app=app)
    async with httpx.AsyncClient(transport=transport, base_url="http://t") as c:
        page = await c.get("/")
        assert page.status_code == 200
        assert '<p id="missing"' in page.text and "three.js is not installed" in page.text
        assert f"npm ci` in {web}" in page.text
        assert page.text.count("<script") == 2  # the notice adds no script (strict CSP)
        assert (await c.get("/vendor/three/three.module.js")).status_code == 404
        assert (await c.get("/static/chart.js")).status_code == 200


async def test_with_three_js_the_page_has_no_notice(caplog: pytest.LogCaptureFixture) -> None:
    if not (WEB_DIR / "node_modules" / "three" / "build" / "three.module.js").exists():
        pytest.skip("three.js is not installed (npm ci in services/twin_state/web)")
    app = FastAPI()
    with caplog.at_level(logging.WARNING):
        app.include_router(router_for(WEB_DIR))
    assert not any("three.js" in r.getMessage() for r in caplog.records)
    transport = httpx.ASGITransport(app=app)
    async with httpx.AsyncClient(transport=transport, base_url="http://t") as c:
        assert 'id="missing"' not in (await c.get("/")).text


def _scale(values: list[float | None]) -> dict[str, float]:
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed")
    script = (
        f"import {{ chartScale }} from {json.dumps((WEB_DIR / 'chart.js').as_uri())};"
        f"console.log(JSON.stringify(chartScale({json.dumps(values)})));"
    )
    out = subprocess.run(
        [node, "--input-type=module", "-e", script],
        capture_output=True,
        text=True,
        timeout=30,
        check=True,
    )
    result: dict[str, float] = json.loads(out.stdout)
    return result


def test_one_start_up_spike_does_not_fix_the_chart_scale() -> None:
    steady = [12.0 + (i % 7) for i in range(200)]  # network, horizon, effective: ~12-18 ms
    s = _scale([9000.0, *steady, None])
    assert 18 <= s["hi"] <= 30, s  # the lines use the chart's height
    assert s["lo"] == 0 and s["clipped"] == 1


def test_the_chart_scale_follows_the_values_up_and_down() -> None:
    assert _scale([])["hi"] == 10
    assert _scale([1.0, 2.0, 3.0])["hi"] == 10  # a floor of 10 ms
    big = _scale([400.0 + i for i in range(100)])
    assert 490 <= big["hi"] <= 700 and big["clipped"] == 0
    assert _scale([-5.0, 1.0])["lo"] == -5


def _display_lag(steps: list[tuple[dict[str, object] | None, float]]) -> list[object]:
    """Feed (hand, now_ms) pairs to chart.js's DisplayLag; what observe() returned for each,
    then what describe() says 2 s after the last."""
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed")
    script = (
        f"import {{ DisplayLag }} from {json.dumps((WEB_DIR / 'chart.js').as_uri())};"
        f"const d = new DisplayLag(); const steps = {json.dumps(steps)};"
        "const out = steps.map(([h, now]) => d.observe(h, now));"
        "out.push(d.describe(steps[steps.length - 1][1] + 2000));"
        "console.log(JSON.stringify(out));"
    )
    out = subprocess.run(
        [node, "--input-type=module", "-e", script],
        capture_output=True,
        text=True,
        timeout=30,
        check=True,
    )
    result: list[object] = json.loads(out.stdout)
    return result


def test_display_lag_is_only_for_new_samples_and_does_not_grow_on_a_frozen_hand() -> None:
    def hand(seq: int, sense_ms: float, glove: str = "g1") -> dict[str, object]:
        return {"glove": glove, "real_seq": seq, "real_t_sense_ns": int(sense_ms * 1e6)}

    out = _display_lag(
        [
            (hand(1, 1000.0), 1030.0),  # the first state: a baseline (it may be old)
            (hand(2, 1020.0), 1045.0),  # new: 25 ms
            (hand(2, 1020.0), 1100.0),  # the same sample again (another part changed): none
            (hand(3, 1020.0), 1500.0),  # re-sent with its old sense time (frozen hand): none
            (hand(4, 1020.0), 3000.0),  # ... still frozen, 2 s on: none, not 1980 ms
            (None, 3100.0),  # no hand at all
            (hand(5, 3080.0), 3110.0),  # a new sample again: 30 ms
            (hand(1, 9000.0, glove="g2"), 9010.0),  # another glove: a new baseline
        ]
    )
    assert out[:8] == [None, 25.0, None, None, None, None, 30.0, None]
    assert out[8] == "display lag: –, held: no new sample for 2.0 s"
    held = _display_lag([(hand(1, 5.0), 10.0), (hand(2, 20.0), 45.0)])
    assert held[2] == "display lag: 25 ms, held: no new sample for 2.0 s"
