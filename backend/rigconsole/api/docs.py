"""``/docs``: Swagger UI from files shipped in the repository (frontend/vendor/swagger-ui,
swagger-ui-dist from npm), so the API description renders with no network. ReDoc is not
served (it would need a second vendored bundle for the same content).

``/docs`` and ``/openapi.json`` are public (api/gate.py): the description holds no secret and
a client needs it to find the login route; every operation in it still needs credentials.
"""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse

SWAGGER_DIR = "/static/vendor/swagger-ui"


def install_docs(app: FastAPI) -> None:
    """Serve Swagger UI at /docs (create the app with ``docs_url=None, redoc_url=None``)."""

    @app.get("/docs", include_in_schema=False)
    def docs() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=app.openapi_url or "/openapi.json",
            title=f"{app.title} API",
            swagger_js_url=f"{SWAGGER_DIR}/swagger-ui-bundle.js",
            swagger_css_url=f"{SWAGGER_DIR}/swagger-ui.css",
            swagger_favicon_url=f"{SWAGGER_DIR}/favicon-32x32.png",
            # no online validator badge (it would call out to the network)
            swagger_ui_parameters={"validatorUrl": None},
        )
