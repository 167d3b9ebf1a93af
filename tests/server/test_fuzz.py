"""Schema fuzzing of the OpenAPI spec (schemathesis): no input gives a 500. The MJPEG stream
(an endless response) is left out."""

import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import not_a_server_error


def test_no_server_errors(service):
    schema = schemathesis.openapi.from_url(f"{service.url}/openapi.json")
    tried = []
    for result in schema.get_all_operations():
        op = result.ok()
        if op.path.endswith("/camera/stream"):
            continue
        tried.append(f"{op.method.upper()} {op.path}")

        @given(case=op.as_strategy())
        @settings(max_examples=12, deadline=None, derandomize=True, database=None,
                  suppress_health_check=list(HealthCheck))
        def fuzz(case):
            case.call_and_validate(checks=[not_a_server_error], timeout=120)

        fuzz()
    assert len(tried) >= 25
