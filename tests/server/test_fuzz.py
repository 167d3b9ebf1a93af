"""Schema fuzzing of the OpenAPI document (schemathesis, every check): no server error, every
answer as the schema says (status, body, headers), and no refused request changes what is
stored (a fingerprint of every table before and after each refused call). Half the cases go to
sessions and jobs that exist, the rest to random ids; positive (schema-valid) and negative
(schema-violating) data alike. A job that a case starts is cancelled and waited for, so that
nothing changes the database behind the next case's back. The MJPEG stream (an endless
response) is left out.

Two operations have rules that JSON Schema cannot state, so the positive-data check (a
schema-valid request must not get 4xx) is not run on them: an archive's cross-field rules
(states = controls + 1, unique trial indices) and a calibration's distinct channels."""

import random
import re

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.errors import Unsatisfiable
from schemathesis import GenerationMode
from schemathesis.specs.openapi.checks import positive_data_acceptance

from tests.web.test_security import fingerprint

pytestmark = pytest.mark.slow  # a service, a learning run or a fuzz campaign

EXAMPLES = 12  # per operation and mode: about 700 calls in all
CROSS_FIELD = ("/api/sessions/import", "/api/calibration")


def _ids(service):
    c = service.client
    sid = service.ready_session(seed=9)
    job = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"}).json()
    assert service.wait_job(job["id"])["status"] == "done"
    fresh = c.post("/api/sessions", json={}).json()["id"]
    return {"session_id": [sid, fresh], "job_id": [job["id"]], "index": [0]}


def _quiet(service):
    """Cancel whatever job a case started and wait for it to end."""
    c = service.client
    for s in c.get("/api/sessions").json():
        if s["job"] is not None:
            c.post(f"/api/jobs/{s['job']['id']}/cancel")
            service.wait_job(s["job"]["id"], timeout=120)


def _fuzz(service, strategy, excluded, tally):
    @given(case=strategy)
    @settings(
        max_examples=EXAMPLES,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    def fuzz(case):
        before = fingerprint(service.db)
        response = case.call(timeout=120)
        tally["calls"] += 1
        try:
            case.validate_response(response, excluded_checks=excluded)
        except Exception as e:  # keep going: report every operation that fails
            tally["failures"].append(f"{case.method} {case.formatted_path}: {e}")
        if response.status_code >= 400:
            tally["refused"] += 1
            assert fingerprint(service.db) == before, (
                f"refused {case.method} {case.formatted_path} changed stored data"
            )
        if response.status_code == 201:
            _quiet(service)

    fuzz()


def test_schema_holds_and_refusals_store_nothing(service):
    schema = schemathesis.openapi.from_url(f"{service.url}/openapi.json")
    known = _ids(service)
    rnd = random.Random(0)
    tally = {"calls": 0, "refused": 0, "failures": []}
    for result in schema.get_all_operations():
        op = result.ok()
        if op.path.endswith("/camera/stream"):
            continue
        names = [p.name for p in op.path_parameters]
        fixed = {n: rnd.choice(known[n]) for n in names if n in known}
        excluded = [positive_data_acceptance] if op.path in CROSS_FIELD else []
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
            strategies = [op.as_strategy(generation_mode=mode)]
            if fixed and op.method.lower() != "delete":
                strategies.append(op.as_strategy(generation_mode=mode, path_parameters=fixed))
            try:
                _fuzz(service, st.one_of(strategies), excluded, tally)
            except Unsatisfiable:  # nothing to get wrong (no parameters, no body)
                assert mode == GenerationMode.NEGATIVE, op.path
    failures = tally["failures"]
    print(
        f"fuzz: {tally['calls']} calls, {tally['refused']} refused, {len(failures)} check failures"
    )
    assert not failures, "\n\n".join(failures[:10])
    assert tally["calls"] >= 800 and tally["refused"] > 0


def test_unsupported_methods_answer_405_with_allow(service):
    """Every path of the document: a method it does not list answers 405, and ``Allow`` names
    exactly the methods the document lists for that path."""
    doc = service.client.get("/openapi.json").json()
    for path, ops in doc["paths"].items():
        url = re.sub(r"\{(\w+)\}", lambda m: "1" if m[1].endswith("_id") else "0", path)
        documented = {m.upper() for m in ops}
        for method in {"OPTIONS", "PUT", "PATCH", "DELETE", "POST"} - documented:
            r = service.client.request(method, url)
            assert r.status_code == 405, (method, path, r.status_code)
            assert set(r.headers["allow"].split(", ")) == documented, (method, path)
