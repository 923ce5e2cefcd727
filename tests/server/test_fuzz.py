"""A short schemathesis run against the served lab: no answer >= 500, no dropped connection, no
case valid by the schema refused but by a rule JSON Schema cannot state (bench/fuzz.py's
BEYOND_SCHEMA); the long run is ``iwip-lab bench --fuzz``."""

from __future__ import annotations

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
    assert report.by_class().get("4xx", 0) > 0 and report.by_class().get("2xx", 0) > 0  # both kinds were reached
    assert list_presets() == before  # a fuzzed wizard save wrote into the temporary copy only
