"""One router per resource; ``server/api/app.py`` includes them all."""

from . import arm, camera, hardware, jobs, live, service, sessions, tracker, trials, view

ROUTERS = [
    service.router,
    sessions.router,
    tracker.router,
    arm.router,
    hardware.router,
    jobs.router,
    trials.router,
    camera.router,
    live.router,
    view.router,
]
