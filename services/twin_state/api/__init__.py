"""The twin's HTTP surface (FastAPI): one router per resource in `routes/`, the typed
dependencies in `deps.py`, the edge (auth before the body, size limit, headers) in `edge.py`."""

from services.twin_state.api.main import WEB_DIR, create_app

__all__ = ["WEB_DIR", "create_app"]
