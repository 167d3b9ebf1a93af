"""The OpenAPI document made true to the answers, so that a client generated from
``/openapi.json`` parses every error: every error body is ``{"detail": "<message>"}``
(``Error``; FastAPI's default schema says 422 carries a list), and each operation lists the
errors it can give:

- every operation: 400 (a Host that is not the service's), 403 (a cross-site request), and
  401 where the API needs a token;
- an id or index in the path: 404; parameters or a body to validate: 422;
- a body: 413 (larger than the limit);
- session and job routes: 409 (the session's state refuses it) and 503 (no worker could start
  or answer).

Unsupported methods answer 405 with ``Allow``: the methods the document lists for the path.
"""

from __future__ import annotations

import re

from fastapi import FastAPI, Request
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match, Mount

from .schemas import Error

OPEN = ("/api/health", "/api/config")
REASONS = {
    400: "the Host header does not name this service",
    401: "a bearer token is required",
    403: "a cross-site request",
    404: "no such session, job or trial",
    409: "the session's state refuses it",
    413: "the body is larger than the limit",
    422: "the request is not valid",
    503: "no worker could start or answer",
}


def errors_of(path: str, method: str, op: dict, token_required: bool) -> list[int]:
    codes = [400, 403]
    if token_required and path not in OPEN:
        codes.append(401)
    if "{" in path:
        codes.append(404)
    if op.get("parameters") or "requestBody" in op:
        codes.append(422)
    if "requestBody" in op:
        codes.append(413)
    if path.startswith(("/api/sessions/{", "/api/jobs/")) or (
        path == "/api/sessions" and method == "post"
    ):
        codes += [409, 503]
    return codes


def install(app: FastAPI, token_required: bool) -> None:
    def openapi() -> dict:
        if app.openapi_schema is None:
            doc = get_openapi(
                title=app.title, version=app.version, description=app.description, routes=app.routes
            )
            schemas = doc.setdefault("components", {}).setdefault("schemas", {})
            schemas["Error"] = Error.model_json_schema()
            schemas.pop("HTTPValidationError", None)
            schemas.pop("ValidationError", None)
            ref = {"$ref": "#/components/schemas/Error"}
            for path, ops in doc["paths"].items():
                for method, op in ops.items():
                    responses = op.setdefault("responses", {})
                    for code in errors_of(path, method, op, token_required):
                        responses[str(code)] = {
                            "description": REASONS[code],
                            "content": {"application/json": {"schema": ref}},
                        }
            app.openapi_schema = doc
        return app.openapi_schema

    app.openapi = openapi

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException):
        headers = dict(exc.headers or {})
        if exc.status_code == 405:  # Starlette names the first route's methods only
            headers["Allow"] = ", ".join(allowed_methods(app, request.url.path))
        return JSONResponse(
            {"detail": str(exc.detail)}, status_code=exc.status_code, headers=headers
        )


def allowed_methods(app: FastAPI, path: str) -> list[str]:
    """The methods the document lists for this path: a literal path (``/api/sessions/import``)
    outranks a template (``/api/sessions/{session_id}``; every path parameter is an integer)."""
    paths = app.openapi()["paths"]
    ops = paths.get(path) or next(
        (
            ops
            for template, ops in paths.items()
            if re.fullmatch(re.sub(r"\{[^}]+\}", "[0-9]+", template), path)
        ),
        {},
    )
    return sorted(m.upper() for m in ops)


class WebMount(Mount):
    """The dashboard's files at ``/``, never matching ``/api``: an API path with an unknown
    method gets the router's 405 (with ``Allow``), an unknown API path a JSON 404."""

    def matches(self, scope):
        if scope["type"] == "http" and scope["path"].startswith("/api"):
            return Match.NONE, {}
        return super().matches(scope)
