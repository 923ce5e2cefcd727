"""A short schemathesis run against the served lab: no answer >= 500, no dropped connection, no
case valid by the schema refused but by a rule JSON Schema cannot state (bench/fuzz.py's
BEYOND_SCHEMA); the long run is ``iwip-lab bench --fuzz``."""

from __future__ import annotations

import socket

import pytest

from bench.fuzz import fuzz, served_lab

pytestmark = pytest.mark.integration  # a served lab under schemathesis


@pytest.mark.timeout(300)  # bounded by its own time limit (240 s); about 15 s on an idle machine
def test_a_short_fuzz_run_gets_no_5xx_accepts_valid_cases_and_leaves_the_presets_alone() -> None:
    from sim_core.config.presets import list_presets

    before = list_presets()
    with served_lab() as url:
        report = fuzz(url, requests=300, time_limit=240, per_case=4)  # short rounds: every kind is reached
    assert report.requests == 300, report
    assert report.server_errors == 0, report.failures
    assert report.rounds >= 3 and report.raw > 0, report
    assert len(report.positive_operations) == report.operations, report  # valid cases reached every operation
    assert report.refused == 0, report.rejected  # the schema is as strict as the server
    assert report.undocumented == [], report.beyond_rules  # what it cannot state, its descriptions say
    assert "DELETE /api/presets/{name}/share" in report.positive_operations  # the new routes are fuzzed
    assert report.by_class().get("4xx", 0) > 0 and report.by_class().get("2xx", 0) > 0  # both kinds were reached
    assert list_presets() == before  # a fuzzed wizard save wrote into the temporary copy only


def _answer(sock: socket.socket) -> bytes:
    """What the lab sends on ``sock`` until it closes it."""
    data = b""
    while chunk := sock.recv(65536):
        data += chunk
    return data


@pytest.mark.timeout(120)
def test_the_fuzzed_lab_is_served_with_the_connection_bounds_of_iwip_lab_serve() -> None:
    with served_lab(max_connections_per_client=2, body_timeout=1.0, header_timeout=30.0) as url:
        port = int(url.rsplit(":", 1)[1])
        held = [socket.create_connection(("127.0.0.1", port), timeout=60) for _ in range(2)]
        try:
            head = b"POST /api/sessions HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
            held[0].sendall(head + b"Content-Length: 40\r\n\r\n{")  # a body that never comes
            with socket.create_connection(("127.0.0.1", port), timeout=60) as third:
                refused = _answer(third)
            assert refused.startswith(b"HTTP/1.1 503") and b"IWIP_MAX_CONNECTIONS_PER_CLIENT" in refused, refused
            late = _answer(held[0])
            assert late.startswith(b"HTTP/1.1 408"), late
        finally:
            for sock in held:
                sock.close()
