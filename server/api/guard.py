"""Cross-site protection of a service that drives an arm, as ASGI middleware.

A loopback service with no token is still reachable from every page the operator's browser
opens: a body-less ``fetch(..., {method: 'POST', mode: 'no-cors'})`` needs no preflight, a
WebSocket is not covered by CORS at all, and DNS rebinding gives a foreign page the service's
own origin. So:

- ``Host`` must name the service (``host_names``; TrustedHost's check, done by Starlette's
  middleware in ``app.py``).
- Every request under ``/api`` and every WebSocket is refused (403) when its ``Origin`` is
  present and not the service's own (``scheme://Host``) or a configured one, and, without an
  ``Origin``, when the browser says it comes from another site or another port
  (``Sec-Fetch-Site: cross-site`` or ``same-site``). This covers reads too: a GET can start a
  worker, and a real arm's worker ramps to its start pose when it starts.
- Scripts (curl, httpx) send neither header and pass; off loopback they need the token.
"""

from __future__ import annotations

import ipaddress

from starlette.datastructures import Headers
from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Receive, Scope, Send

FOREIGN_SITES = ("cross-site", "same-site")  # same-site: the same host on another port


def host_names(bound: str, extra: list[str]) -> list[str]:
    """The names a request's Host may carry: the bound address and, on loopback, its usual
    spellings; on a wildcard address any name (the token guards it) unless names are given."""
    if bound in ("0.0.0.0", "::", ""):
        return list(extra) or ["*"]
    names = {bound, *extra}
    try:
        if bound == "localhost" or ipaddress.ip_address(bound).is_loopback:
            names |= {"localhost", "127.0.0.1", "::1", "[::1]"}
    except ValueError:
        pass
    return sorted(names)


class SameOrigin:
    def __init__(self, app: ASGIApp, allowed_origins: list[str]):
        self.app = app
        self.allowed = {o.rstrip("/") for o in allowed_origins}

    def refusal(self, scope: Scope) -> str | None:
        if scope["type"] == "http" and not scope["path"].startswith("/api"):
            return None  # the dashboard's files
        h = Headers(scope=scope)
        origin = h.get("origin")
        scheme = "https" if scope.get("scheme") in ("https", "wss") else "http"
        own = f"{scheme}://{h.get('host', '')}"
        if origin is not None:
            if origin.rstrip("/") in self.allowed or origin == own:
                return None
            return f"cross-origin request from {origin} refused"
        site = h.get("sec-fetch-site")
        if site in FOREIGN_SITES:
            return f"{site} request refused (Sec-Fetch-Site)"
        return None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        why = self.refusal(scope) if scope["type"] in ("http", "websocket") else None
        if why is None:
            await self.app(scope, receive, send)
        elif scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 4403, "reason": why})
        else:
            await JSONResponse({"detail": why}, status_code=403)(scope, receive, send)
