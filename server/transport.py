"""What travels on a worker's request pipe: requests ``(id, kind, args)`` and ``Reply``s with an
HTTP status, so that the web process can answer with the worker's own reason."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Reply:
    ok: bool
    data: dict
    status: int = 200


def error(status: int, message: str) -> Reply:
    return Reply(False, {"detail": message}, status)
