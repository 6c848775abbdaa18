"""Schemathesis against the API's own /openapi.json (issue 12, finding 9): requests generated from
the schema (valid and invalid: wrong types, out-of-range integers, odd strings, bodies of every
documented kind, with and without a token) against the real server on the private Redis. No
answer may be a 5xx, and every answer must be what the schema documents (status code, content
type, body schema: so the 422s must be the ErrorBody the handlers send).

SCHEMATHESIS_EXAMPLES requests (default 400, a few seconds); `make fuzz` runs
more. GET /api/v1/events is left out: it is a farm-wide stream that never ends by design (its
id checks are tested in test_input.py).
"""

from __future__ import annotations

import os

import pytest
import schemathesis
from farm_harness import ApiServer, submit
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from schemathesis import GenerationMode
from schemathesis.checks import (
    content_type_conformance,
    negative_data_rejection,
    not_a_server_error,
    response_schema_conformance,
    status_code_conformance,
)

from scenes import feature_scene
from service.settings import Settings
from worker.queue import Queue

EXAMPLES = int(os.environ.get("SCHEMATHESIS_EXAMPLES", "400"))  # requests in all
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance,
          response_schema_conformance, negative_data_rejection]  # fmt: skip


@pytest.fixture(scope="module")
def api_schema(redis_server, tmp_path_factory):
    settings_ = Settings(redis_url=redis_server.url, data_dir=tmp_path_factory.mktemp("data"),
                         assembler=False, max_upload_bytes=1 << 20, keepalive_s=1.0)  # fmt: skip
    server = ApiServer(settings_).start()
    queue = Queue.from_url(redis_server.url)
    queue.r.flushall()
    submit(queue, feature_scene(8, 8), 4)  # one job, so that GET /jobs lists something
    queue.r.close()
    schema = schemathesis.openapi.from_url(server.url + "/openapi.json")
    yield schema.exclude(path="/api/v1/events"), server
    server.stop()


def test_no_server_errors_and_answers_as_documented(api_schema):
    """Valid and invalid requests, over every operation (schemathesis' pytest plugin is not
    used: its fixture loading fails under pytest 9)."""
    schema, server = api_schema
    cases = st.one_of(schema.as_strategy(GenerationMode.POSITIVE),
                      schema.as_strategy(GenerationMode.NEGATIVE))  # fmt: skip
    seen: list[int] = []

    @given(case=cases)
    @settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck),
              database=None)  # fmt: skip
    def run(case):
        # A well-formed bearer header (schemathesis makes up its token) carries the admin's
        # token, so that every operation is reached; a missing or malformed one is sent as
        # generated, and must be the documented 401.
        if (case.headers or {}).get("Authorization", "").startswith("Bearer "):
            case.headers["Authorization"] = server.headers["Authorization"]
        response = case.call(timeout=30)
        seen.append(response.status_code)
        case.validate_response(response, checks=CHECKS)

    run()
    assert len(seen) >= EXAMPLES // 2 and all(code < 500 for code in seen)
