"""A schemathesis pass over the live server's /openapi.json: no 5xx, responses match the schema."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
import schemathesis
from api_support import Live, MemoryHistory
from hypothesis import HealthCheck, given, settings
from schemathesis.specs.openapi.checks import positive_data_acceptance

STREAMING = {"get_mjpeg_stream"}  # never ends by design; covered by its own tests
# A schema cannot say "since before until" or "no 31 February": such schema-valid history queries are
# rightly 422, so the check that every schema-valid request succeeds is left out there.
# LL-HLS: `_HLS_part` without `_HLS_msn`, or a segment too far ahead, is 400 by the HLS spec
# (RFC 8216bis, 6.2.5.2), which a schema cannot say either.
# A zone or line id the schema allows is 404 unless the camera has it (these cameras have none).
SEMANTIC_REFUSALS = {"get_history", "get_hls_playlist", "get_zone_history", "get_line_history"}


def fuzz(operation: Any, base_url: str, headers: dict[str, str], excluded: list[Any]) -> Callable[[], None]:
    @given(case=operation.as_strategy())
    @settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck), database=None)
    def check(case: schemathesis.Case) -> None:
        response = case.call(base_url=base_url, headers=headers, timeout=10)
        assert response.status_code < 500, (case.method, case.formatted_path, response.text)
        case.validate_response(response, headers=headers, excluded_checks=excluded)

    return check  # type: ignore[no-any-return]


@pytest.mark.slow
@pytest.mark.parametrize("token", [None, "fuzz-token"])
def test_api_openapi_fuzz_finds_no_server_error(serve, token: str | None) -> None:  # type: ignore[no-untyped-def]
    live: Live = serve(
        token=token, history=MemoryHistory({"cam0": [(1e9 + i, i % 3, 1.0) for i in range(50)]})
    )
    schema = schemathesis.openapi.from_url(f"{live.url}/openapi.json")
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    tested = []
    for result in schema.get_all_operations():
        operation = result.ok()
        op_id = operation.definition.raw.get("operationId")
        if op_id in STREAMING:
            continue
        tested.append(op_id)
        excluded = [positive_data_acceptance] if op_id in SEMANTIC_REFUSALS else []
        fuzz(operation, live.url, headers, excluded)()
    assert len(tested) >= 8
