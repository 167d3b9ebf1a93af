"""The FastAPI application, assembled: the routers of ``routes/`` under /api (OpenAPI at
/docs), the dashboard's static files at /, the cross-site guards, the error answers. Handlers
are plain ``def`` (FastAPI runs them in its thread pool), so a worker busy optimising never
blocks the event loop; the e-stop route is ``async`` and needs neither."""

from __future__ import annotations

import secrets
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.middleware.trustedhost import TrustedHostMiddleware
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles

from ..db import make_engine
from ..manager import Manager
from ..settings import ServiceSettings
from . import openapi
from .deps import Context, Refused
from .guard import SameOrigin, host_names
from .openapi import WebMount
from .routes import ROUTERS


def _lifespan(ctx: Context):
    @asynccontextmanager
    async def lifespan(app: FastAPI):
        n = ctx.manager.mark_interrupted(None, "the service stopped while it ran")
        if n:
            print(f"pilco-lab: {n} job(s) from before the restart marked interrupted")
        if ctx.token is not None:
            print(
                f"pilco-lab: bound to {ctx.settings.host}: the API requires "
                f"'Authorization: Bearer {ctx.token}'",
                flush=True,
            )
        view = None
        if ctx.settings.viser_port:
            from ..view3d import SceneView

            view = app.state.view = SceneView(
                ctx.engine, ctx.settings.host, ctx.settings.viser_port
            )
        yield
        if view is not None:
            view.close()
        ctx.manager.close(timeout=2.5)
        ctx.safety_pool.shutdown(wait=False)

    return lifespan


def _errors(app: FastAPI) -> None:
    @app.exception_handler(RequestValidationError)
    def invalid(_request: Request, exc: RequestValidationError):
        """422 with one readable message (the offending input is not echoed: it may be NaN,
        which JSON cannot carry)."""
        parts = [
            f"{'.'.join(str(p) for p in e['loc'] if p != 'body')}: {e['msg']}" for e in exc.errors()
        ]
        return JSONResponse({"detail": "; ".join(parts)}, status_code=422)

    @app.exception_handler(Refused)
    def refused(_request: Request, exc: Refused):
        return JSONResponse(exc.data, status_code=exc.status)

    @app.exception_handler(ValueError)
    def value_error(_request: Request, exc: ValueError):
        return JSONResponse({"detail": str(exc)}, status_code=422)


def create_app(settings: ServiceSettings | None = None) -> FastAPI:
    settings = settings or ServiceSettings()
    engine = make_engine(settings.db_path)
    token = settings.token or (secrets.token_urlsafe(24) if settings.needs_token else None)
    ctx = Context(
        settings,
        engine,
        Manager(engine, str(settings.db_path), str(settings.data), settings.max_workers),
        token,
    )
    app = FastAPI(
        title="pilco-lab",
        version="0.1.0",
        lifespan=_lifespan(ctx),
        description="PILCO learning sessions on a low-cost arm (RSS 2011).",
        max_body_size=settings.max_body_bytes,
    )
    app.state.ctx = ctx
    app.state.settings, app.state.engine, app.state.manager = settings, engine, ctx.manager
    # outermost last: Host first, then the origin rules, then CORS for configured origins
    if settings.allowed_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.allowed_origins,
            allow_methods=["*"],
            allow_headers=["*"],
        )
    app.add_middleware(SameOrigin, allowed_origins=settings.allowed_origins)
    app.add_middleware(
        TrustedHostMiddleware, allowed_hosts=host_names(settings.host, settings.allowed_hosts)
    )
    for router in ROUTERS:
        app.include_router(router)
    _errors(app)
    openapi.install(app, token_required=token is not None)
    if settings.web.is_dir():
        app.router.routes.append(
            WebMount("/", StaticFiles(directory=settings.web, html=True), name="web")
        )
    return app
