"""``iwip-lab bench --fuzz``: schemathesis against ``/openapi.json`` of a lab served on loopback; counts answers by status.

Every operation of the OpenAPI document gets cases in turn (rounds of valid cases, invalid
cases and raw bodies, each round with a new seed; half of the rounds aimed at the ``default``
session so they reach past the 404), until ``requests`` requests were sent or ``time_limit`` s passed. The server runs in
this process with its presets copied to a temporary folder (a fuzzed wizard ``save`` writes
there, never into the repository). The goal: no answer >= 500 and no dropped connection.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

SKIPPED = ("/tune",)
"""Operations left out: the automatic tuner (tens of seconds of work per request)."""
BEYOND_SCHEMA: dict[str, str] = {
    # the 422's msg says -> the operation's schema (its descriptions) says
    "must be smaller than": "plant.wheel_r_inner must be smaller than plant.wheel_r_outer",  # one key against another
    "must not be before": "disturbance.d_t1 must not be before disturbance.d_t0",  # the same
    "is before t0": "t1 >= t0",  # a time window's end before its start (two query parameters)
    "Riccati": "Riccati",  # LQR weights whose Riccati equation has no stabilizing solution
    "inertia": "inertia",  # a plant whose inertia about the pivot is 0 (a sum of several keys)
    "is outside the run": "outside the run",  # a time or step beyond the run's present (the run's state)
    "variants (0-based)": "variants (0-based",  # a variant beyond the named preset's count (the preset's contents)
    "invalid TOML": "TOML",  # an imported preset's text (its own parser)
    "the session has no preset": "the session has no preset",
    "unknown column": "unknown column",  # a CSV column the log does not have (the log's layout)  # the wizard on an imported replay (the session's state)
    "Input should be a valid integer": "16.0",  # 16.0: an integer to JSON Schema, refused as one by the API
    "(events in order)": "none after steps",  # a replay's event step against the document's steps
}
"""What a 422 may refuse in a case valid by the schema: rules JSON Schema cannot state (values
compared with each other, with the run's state or with a named document's contents), each said
in the answer's ``msg`` (the key) and documented in the operation's schema (the value: a
phrase of its descriptions, its referenced components included). Any other refusal of a valid
case counts in :attr:`FuzzReport.refused`; one by a rule its operation does not document, in
:attr:`FuzzReport.undocumented`."""


@dataclass
class FuzzReport:
    """What the fuzz run saw: answers by status, failures (>= 500 or dropped) with examples."""

    requests: int = 0
    by_status: Counter[int] = field(default_factory=Counter)
    dropped: int = 0
    failures: list[str] = field(default_factory=list)
    operations: int = 0
    rounds: int = 0
    wall: float = 0.0
    timed_out: bool = False
    raw: int = 0  # requests with a raw (often malformed) JSON body
    positive: int = 0  # cases valid by the schema (schemathesis' positive mode)
    positive_operations: set[str] = field(default_factory=set)  # "METHOD /path" of the operations they reached
    refused: int = 0  # of those, answered 400, 422... (schemathesis' positive_data_acceptance failed)
    beyond_schema: int = 0  # of those, refused by a rule of BEYOND_SCHEMA (not counted in refused)
    beyond_rules: Counter[str] = field(default_factory=Counter)  # "rule @ METHOD /path": how often
    undocumented: list[str] = field(default_factory=list)  # "rule @ METHOD /path" whose schema does not say it
    rejected: list[str] = field(default_factory=list)  # the first 50 of them: "METHOD /path body -> status: detail"
    unsatisfiable: int = 0  # (operation, mode) pairs with no case to generate

    def by_class(self) -> dict[str, int]:
        """Answers per status class (``2xx``, ``4xx``, ``5xx``...) plus ``dropped`` connections."""
        out: Counter[str] = Counter()
        for status, n in self.by_status.items():
            out[f"{status // 100}xx"] += n
        out["dropped"] = self.dropped
        return dict(sorted(out.items()))

    @property
    def server_errors(self) -> int:
        """Answers >= 500 plus dropped connections."""
        return sum(n for s, n in self.by_status.items() if s >= 500) + self.dropped


@contextmanager
def served_lab(**settings: Any) -> Iterator[str]:
    """A lab on 127.0.0.1 (a free port) in a thread, presets in a temporary copy, served by uvicorn
    with the configuration of ``iwip-lab serve`` (``server.main.uvicorn_config``: the connection
    bounds of ``server/connections.py``); ``settings`` override the lab's. Yields its base URL."""
    import logging

    import uvicorn

    from server.app import create_app
    from server.main import bind, uvicorn_config
    from server.settings import Settings
    from sim_core.config.presets import presets_dir

    with tempfile.TemporaryDirectory(prefix="iwip-fuzz-") as tmp:
        presets = Path(tmp) / "presets"
        shutil.copytree(presets_dir(), presets)
        saved = {k: os.environ.get(k) for k in ("IWIP_PRESETS_DIR", "IWIP_DATA_DIR")}
        os.environ["IWIP_PRESETS_DIR"] = str(presets)
        os.environ["IWIP_DATA_DIR"] = str(Path(tmp) / "data")
        try:
            lab_settings = Settings(host="127.0.0.1", port=0, **settings)
            app = create_app(lab_settings)
            sock = bind("127.0.0.1", 0)
            port = sock.getsockname()[1]
            server = uvicorn.Server(uvicorn_config(app, lab_settings))
            logging.getLogger("uvicorn.error").setLevel(logging.CRITICAL)  # (fuzzed heads: not worth a line each)
            thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
            thread.start()
            deadline = time.monotonic() + 60
            while not server.started and time.monotonic() < deadline:
                time.sleep(0.05)
            if not server.started:
                raise RuntimeError("the lab did not start")
            try:
                yield f"http://127.0.0.1:{port}"
            finally:
                server.should_exit = True
                thread.join(timeout=10)
                sock.close()
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v


def _bound(send: Callable[[str, str, bytes], None], method: str, path: str) -> Callable[[bytes], None]:
    """``send`` with its method and path fixed: a one-argument test body for ``@given``."""

    def one(body: bytes) -> None:
        send(method, path, body)

    return one


def raw_bodies() -> Any:
    """Hypothesis strategy of raw bodies: JSON built from the lab's own keys (with huge, non-finite
    and wrongly typed values), the same cut short, and random bytes."""
    import json

    from hypothesis import strategies as st

    from sim_core import REGISTRY

    keys = [*REGISTRY.specs, *FIELD_NAMES]
    scalars = (
        st.none()
        | st.booleans()
        | st.integers(min_value=-(2**70), max_value=2**70)
        | st.integers(min_value=10**300, max_value=10**400)
        | st.floats()
        | st.text(max_size=20)
    )
    values = st.recursive(
        scalars,
        lambda inner: (
            st.lists(inner, max_size=4)
            | st.dictionaries(st.sampled_from(keys) | st.text(max_size=12), inner, max_size=6)
        ),
        max_leaves=16,
    )
    as_json = values.map(lambda v: json.dumps(v).encode())
    return st.one_of(as_json, as_json.map(lambda b: b[: max(0, len(b) - 2)]), st.binary(max_size=120))


FIELD_NAMES = (
    "action", "steps", "speed", "preset", "controller", "params", "start", "id", "force", "duration",
    "controllers", "session", "push", "t", "values", "prescribed", "apply", "label", "name", "budget",
    "seed", "compare", "result", "overwrite", "key",
)  # fmt: skip
"""Field names of the request bodies, so raw bodies reach past 'unknown key'."""


def documented(doc: dict[str, Any], method: str, path: str) -> str:
    """The text of operation ``method path`` of the OpenAPI document ``doc`` with every component
    it refers to (recursively): where its rules are documented."""
    import json

    seen: set[str] = set()
    parts: list[str] = []
    todo: list[Any] = [doc["paths"][path][method.lower()]]
    while todo:
        text = json.dumps(todo.pop())
        parts.append(text)
        for ref in re.findall(r'"\$ref": "#/components/schemas/([^"]+)"', text):
            if ref not in seen:
                seen.add(ref)
                todo.append(doc["components"]["schemas"][ref])
    return "\n".join(parts)


class _Sender:
    """Sends cases to the lab on one HTTP session and counts their answers in ``report``, until
    ``requests`` were sent or ``time_limit`` s passed (then it sends nothing more)."""

    def __init__(self, base_url: str, report: FuzzReport, requests: int, time_limit: float) -> None:
        import requests as http

        self.base_url, self.report, self.requests, self.time_limit = base_url, report, requests, time_limit
        self.session = http.Session()
        self.connection_error = http.RequestException
        self.t0 = time.monotonic()
        self.document: dict[str, Any] | None = None  # /openapi.json, read when first needed

    def documented(self, method: str, path: str) -> str:
        """:func:`documented` in the lab's ``/openapi.json`` (read once)."""
        if self.document is None:
            self.document = self.session.get(f"{self.base_url}/openapi.json", timeout=60).json()
        return documented(self.document, method, path)

    def more(self) -> bool:
        """True while the budget (requests, time) is not spent."""
        return self.report.requests < self.requests and time.monotonic() - self.t0 <= self.time_limit

    def send(self, case: Any) -> None:
        """One schemathesis case; a case valid by the schema also goes through schemathesis'
        ``positive_data_acceptance`` check (refused with 400 or 422: the schema is looser than the server)."""
        if not self.more():
            return
        self.report.requests += 1
        try:
            response = case.call(base_url=self.base_url, session=self.session, timeout=60)
        except self.connection_error as exc:
            self._dropped(f"{case.method} {case.formatted_path}: connection: {exc}")
            return
        self._count(response, f"{case.method} {case.formatted_path}")
        if case.meta is not None and case.meta.generation.mode.is_positive:
            self._positive(case, response)

    def _positive(self, case: Any, response: Any) -> None:
        from schemathesis.core.failures import Failure, FailureGroup
        from schemathesis.specs.openapi.checks import positive_data_acceptance

        self.report.positive += 1
        self.report.positive_operations.add(f"{case.method.upper()} {case.path}")
        try:
            case.validate_response(response, checks=[positive_data_acceptance])
        except (Failure, FailureGroup):
            rule = next((r for r in BEYOND_SCHEMA if r in response.text), None)
            if response.status_code == 422 and rule is not None:
                where = f"{rule} @ {case.method.upper()} {case.path}"
                self.report.beyond_schema += 1
                self.report.beyond_rules[where] += 1
                if (
                    BEYOND_SCHEMA[rule] not in self.documented(case.method, case.path)
                    and where not in self.report.undocumented
                ):
                    self.report.undocumented.append(where)
                return
            self.report.refused += 1
            if len(self.report.rejected) < 50:
                self.report.rejected.append(
                    f"{case.method} {case.path} {case.body!r:.200} -> {response.status_code}: {response.text[:300]}"
                )

    def send_raw(self, method: str, path: str, body: bytes) -> None:
        """One raw (often malformed) JSON ``body``."""
        if not self.more():
            return
        self.report.requests += 1
        self.report.raw += 1
        try:
            response = self.session.request(
                method, self.base_url + path, data=body, headers={"content-type": "application/json"}, timeout=60
            )
        except self.connection_error as exc:
            self._dropped(f"{method} {path} (raw body): connection: {exc}")
            return
        self._count(response, f"{method} {path} raw {body[:80]!r}")

    def _dropped(self, text: str) -> None:
        self.report.dropped += 1
        self.report.failures.append(text[:300])
        self.session.close()

    def _count(self, response: Any, what: str) -> None:
        self.report.by_status[response.status_code] += 1
        if response.status_code >= 500 and len(self.report.failures) < 50:
            self.report.failures.append(f"{what} -> {response.status_code}: {response.text[:200]}")


def _operations(base_url: str) -> list[Any]:
    """The fuzzed operations of the lab's ``/openapi.json`` (all but ``SKIPPED``); raises if one is invalid."""
    import schemathesis
    from schemathesis.core.result import Ok

    schema = schemathesis.openapi.from_url(f"{base_url}/openapi.json")
    ops = []
    for result in schema.get_all_operations():
        if not isinstance(result, Ok):  # the lab's own document must be valid
            raise RuntimeError(f"invalid operation in /openapi.json: {result.err()}")
        if not any(result.ok().path.endswith(s) for s in SKIPPED):
            ops.append(result.ok())
    return ops


def fuzz(base_url: str, requests: int = 10_000, time_limit: float = 1800.0, per_case: int = 25) -> FuzzReport:
    """Send at least ``requests`` schemathesis cases to the lab at ``base_url`` (within ``time_limit`` s)."""
    from hypothesis import HealthCheck, Phase, given, seed, settings
    from hypothesis.errors import Unsatisfiable
    from schemathesis import GenerationMode

    ops = _operations(base_url)
    report = FuzzReport(operations=len(ops))
    sender = _Sender(base_url, report, requests, time_limit)
    raw_ops = [
        (op.method.upper(), op.path.replace("{session_id}", "default"))
        for op in ops
        if op.method.lower() in ("post", "put", "patch") and op.path.replace("{session_id}", "").count("{") == 0
    ]
    run = settings(
        max_examples=per_case,
        deadline=None,
        database=None,
        phases=[Phase.generate],
        suppress_health_check=list(HealthCheck),
    )
    while sender.more():
        kind = report.rounds % 3  # 0: valid cases, 1: invalid cases, 2: raw bodies
        if kind == 2:
            for method, path in raw_ops:
                seed(report.rounds)(run(given(raw_bodies())(_bound(sender.send_raw, method, path))))()
        else:
            mode = GenerationMode.POSITIVE if kind == 0 else GenerationMode.NEGATIVE
            for op in ops:
                aimed = "{session_id}" in op.path and (report.rounds // 3) % 2 == 0
                strategy = op.as_strategy(
                    generation_mode=mode, path_parameters={"session_id": "default"} if aimed else None
                )
                try:
                    seed(report.rounds)(run(given(strategy)(sender.send)))()
                except Unsatisfiable:  # nothing to make invalid (an operation without inputs)
                    report.unsatisfiable += 1
        report.rounds += 1
    report.wall = time.monotonic() - sender.t0
    report.timed_out = report.requests < requests
    return report


def main(requests: int = 10_000, time_limit: float = 1800.0) -> int:
    """Serve a lab, fuzz it, print the counts; exit status 0 when nothing answered >= 500 or dropped."""
    print(f"iwip-lab bench --fuzz: {requests} schemathesis requests (at most {time_limit:g} s) ...", flush=True)
    with served_lab() as url:
        r = fuzz(url, requests=requests, time_limit=time_limit)
    classes = ", ".join(f"{k} {v}" for k, v in r.by_class().items())
    print(f"  operations fuzzed        {r.operations} (skipped: POST .../tune)")
    print(
        f"  requests                 {r.requests} in {r.wall:.0f} s ({r.requests / max(r.wall, 1e-9):.0f}/s), {r.rounds} rounds"
    )
    print(f"  answers by class         {classes}")
    print(f"  answers by status        {', '.join(f'{s}: {n}' for s, n in sorted(r.by_status.items()))}")
    print(f"  raw-body requests        {r.raw} (of the {r.requests})")
    print(f"  >= 500 or dropped        {r.server_errors} (target 0)")
    print(
        f"  valid cases refused      {r.refused} of {r.positive} (target 0; {r.beyond_schema} more by rules beyond JSON Schema)"
    )
    for line in r.failures[:10]:
        print(f"    {line}")
    if r.timed_out:
        print(f"  stopped at the time limit after {r.requests} of {requests} requests")
    return 0 if r.server_errors == 0 and not r.timed_out else 1
