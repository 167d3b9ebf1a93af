"""What the service says of itself: health and the dashboard's configuration (both open)."""

from __future__ import annotations

from fastapi import APIRouter, Request

from ..deps import Ctx

router = APIRouter(prefix="/api", tags=["service"])


@router.get("/config")
def config(ctx: Ctx):
    """What the dashboard needs to know before it has a token: where the 3-D view is, and
    whether the API needs a token."""
    return {"viser_port": ctx.settings.viser_port or None, "token_required": ctx.token is not None}


@router.get("/health")
def health(ctx: Ctx, request: Request):
    ctx.manager.reap()
    return {
        "status": "ok",
        "version": request.app.version,
        "workers": len(ctx.manager.handles),
        "live_sockets": ctx.live_sockets,
    }
