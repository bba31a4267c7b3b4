"""The app factory: ``create_app(settings) -> FastAPI``."""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel

import graspose
from graspose.app.metrics import Metrics
from graspose.app.pool import SolverPool
from graspose.app.service import PoseService
from graspose.app.settings import Settings
from graspose.app.stores import make_store
from graspose.rest.deps import SECURITY_SCHEMES
from graspose.rest.middleware import BodyLimitMiddleware, MetricsMiddleware
from graspose.rest.problems import install_problem_handlers
from graspose.rest.routes import REQUEST_SCHEMAS, router, v1
from graspose.rest.schemas import ProblemSchema

log = logging.getLogger("graspose.rest")

#: On shutdown, solver workers still busy this long after the servers drained are killed.
POOL_CLOSE_GRACE_S = 1.0

DESCRIPTION = """\
Pose determination of a grasped object from joint angles and torque flags.

Conventions: SI units (metres, radians), the palm frame (x right, y out of the
palm toward the fingers, z out of the plane). A pose `{x, y, theta}` maps an
object point p to R(theta) p + (x, y); as a `geometry_msgs/Pose` it is
position (x, y, 0) and orientation the quaternion (0, 0, sin(theta/2), cos(theta/2)).

Errors are `application/problem+json` (RFC 9457) with `field` naming the failing
field and, for schema errors, an `errors` list.
"""


def create_app(settings: Settings | None = None, *, warm_pool: bool = True) -> FastAPI:
    """Build the REST app; the store, the solver pool and the metrics belong to it alone."""
    settings = settings or Settings()
    metrics = Metrics()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        store = make_store(settings, metrics)
        pool = SolverPool(
            workers=settings.workers,
            margin_s=settings.deadline_margin_ms / 1000.0,
            queue_timeout_s=settings.queue_timeout_s,
        )
        await pool.start(warm=warm_pool)
        app.state.service = PoseService(settings, store, pool, metrics)
        log.info(
            "graspose %s ready: store %s, %d solver worker(s)",
            graspose.__version__, store.kind, settings.workers,
        )  # fmt: skip
        try:
            yield
        finally:
            # HTTP and gRPC have drained by now (their graces ran): a solve still running
            # answers nobody, so the workers get a short grace and are then killed.
            await pool.close(timeout_s=POOL_CLOSE_GRACE_S)
            await store.close()

    app = FastAPI(
        title="graspose",
        version=graspose.__version__,
        description=DESCRIPTION,
        lifespan=lifespan,
        docs_url=None,  # served below from the package's own Swagger UI files (offline)
        redoc_url=None,
    )
    app.state.settings = settings
    app.state.metrics = metrics
    install_problem_handlers(app)
    app.include_router(router)
    app.include_router(v1)
    app.add_middleware(
        BodyLimitMiddleware,
        max_bytes=settings.max_body_bytes,
        max_object_bytes=settings.max_object_body_bytes,
    )
    app.add_middleware(MetricsMiddleware, metrics=metrics)
    _document_schemas(app)
    _serve_docs_offline(app)
    return app


#: Swagger UI's files, shipped in the package: a cell network has no internet for a CDN.
SWAGGER_UI = Path(__file__).resolve().parent / "static" / "swagger-ui"


def _serve_docs_offline(app: FastAPI) -> None:
    """``/docs`` from :data:`SWAGGER_UI` (FastAPI's default page loads it from a CDN)."""
    app.mount("/static/swagger-ui", StaticFiles(directory=SWAGGER_UI), name="swagger-ui")

    @app.get("/docs", include_in_schema=False)
    async def swagger_ui() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=app.openapi_url or "/openapi.json",
            title="graspose - Swagger UI",
            swagger_js_url="/static/swagger-ui/swagger-ui-bundle.js",
            swagger_css_url="/static/swagger-ui/swagger-ui.css",
            swagger_favicon_url="/static/swagger-ui/favicon-32x32.png",
        )


def _document_schemas(app: FastAPI) -> None:
    """Put the problem schema (every route's error responses) and the request bodies' schemas
    (the routes' ``openapi_extra``: no route validates with them) in the components, and the
    API key's security schemes on every route that asks for one."""
    base = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = base()
            components = schema.setdefault("components", {})
            schemas = components.setdefault("schemas", {})
            models: list[type[BaseModel]] = [ProblemSchema, *REQUEST_SCHEMAS.values()]
            for model in models:
                doc = model.model_json_schema(ref_template="#/components/schemas/{model}")
                schemas.update(doc.pop("$defs", {}))
                schemas[model.__name__] = doc
            components["schemas"] = dict(sorted(schemas.items()))
            for path in schema.get("paths", {}).values():
                for operation in path.values():
                    if "401" in operation.get("responses", {}):  # the /v1 routes (get_cell)
                        operation["security"] = [{name: []} for name in SECURITY_SCHEMES]
            components["securitySchemes"] = SECURITY_SCHEMES
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
