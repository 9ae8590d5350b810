"""The 3D page and what it loads: `/`, its own `/static` assets, three.js, and `/docs`.

Only named files are served (no directory is mounted): the page's script and style sheet,
the two three.js modules it imports, and the three swagger-ui files `/docs` uses. Nothing else
of `web/` (node_modules, the lockfile, `.npmrc`) is reachable.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, HTTPException, Request
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import FileResponse, JSONResponse, Response

WEB_DIR = Path(__file__).resolve().parents[2] / "web"

# URL folder → (folder under web/, the files it serves)
ASSETS: dict[str, tuple[str, frozenset[str]]] = {
    "static": (".", frozenset({"twin.js", "twin.css"})),
    "vendor/three": ("node_modules/three/build", frozenset({"three.module.js", "three.core.js"})),
    "vendor/swagger": (
        "node_modules/swagger-ui-dist",
        frozenset({"swagger-ui-bundle.js", "swagger-ui.css", "favicon-32x32.png"}),
    ),
}


def asset(web_dir: Path, folder: str, name: str) -> Path | None:
    """The file behind /{folder}/{name} when it is one the page needs and is installed."""
    where, names = ASSETS[folder]
    path = web_dir / where / name
    return path if name in names and path.is_file() else None


def router_for(web_dir: Path) -> APIRouter:
    router = APIRouter(include_in_schema=False)

    @router.get("/")
    async def index() -> Response:
        page = web_dir / "index.html"
        if not page.exists():
            return JSONResponse({"detail": "the web page is not installed"}, status_code=404)
        return FileResponse(page, headers={"Cache-Control": "no-store"})

    @router.get("/docs")
    async def docs(request: Request) -> Response:
        title = request.app.title
        if asset(web_dir, "vendor/swagger", "swagger-ui-bundle.js") is None:
            # npm ci not run: the stock page (it needs the internet)
            return get_swagger_ui_html(openapi_url="/openapi.json", title=title)
        return get_swagger_ui_html(
            openapi_url="/openapi.json",
            title=title,
            swagger_js_url="/vendor/swagger/swagger-ui-bundle.js",
            swagger_css_url="/vendor/swagger/swagger-ui.css",
            swagger_favicon_url="/vendor/swagger/favicon-32x32.png",
        )

    def serve(folder: str, name: str) -> FileResponse:
        path = asset(web_dir, folder, name)
        if path is None:
            raise HTTPException(404, "not found")
        return FileResponse(path)

    @router.get("/static/{name}")
    async def static(name: str) -> FileResponse:
        return serve("static", name)

    @router.get("/vendor/three/{name}")
    async def three(name: str) -> FileResponse:
        return serve("vendor/three", name)

    @router.get("/vendor/swagger/{name}")
    async def swagger(name: str) -> FileResponse:
        return serve("vendor/swagger", name)

    return router
