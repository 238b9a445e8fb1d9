"""The API against schemathesis: a server started here on 127.0.0.1 (the real app over real
HTTP, jobs held by a stand-in executor so that nothing trains), fuzzed through its own
/openapi.json with a token, every phase (boundary values, random data, sequences of calls
through the links between operations) and every check but two. The assertion is
schemathesis's verdict: no 5xx, no response outside its documented status codes, content
types, headers and schemas, no malformed request accepted, no call served without its
token.

Two checks are left out, each for a reason outside this server:
- ``positive_data_acceptance``: a job's ``config`` is an object of any shape in the schema
  (its options depend on ``kind``), so schema-valid configs are mostly rejected with a 422
  naming the field, as they should be; and the check's "valid" cases include integers past
  a documented maximum (2**63 as a float).
- ``allow_header_conformance``: Starlette answers an unrouted method with the ``Allow`` of
  the first route of that path only (GET and POST of /api/jobs are two routes).

``/api/events`` is left out too: it is a stream that never ends, which a fuzzer waiting
for whole responses cannot test; tests/app/test_units.py reads it.

The fast run makes about 1,300 cases in some 20 s; ``-m slow`` fuzzes for 10 minutes.
"""

from __future__ import annotations

import re
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from conftest import TEST_TOKEN, HeldExecutor, free_port, server_settings, wait_for

pytest.importorskip("schemathesis", reason="API fuzzing needs the 'dev' extra")

SCHEMATHESIS = str(Path(sys.executable).with_name("st"))
LEFT_OUT_CHECKS = "positive_data_acceptance,allow_header_conformance"


@pytest.fixture
def live_server(tmp_path) -> Iterator[str]:
    import uvicorn

    from app.main import create_app

    port = free_port()
    settings = server_settings(tmp_path, allowed_hosts=[], workers=1,
                               data_roots=[tmp_path / "data"])
    server = uvicorn.Server(uvicorn.Config(create_app(settings, HeldExecutor()),
                                           host="127.0.0.1", port=port, log_level="error"))
    thread = threading.Thread(target=server.run, name="fuzzed-server", daemon=True)
    thread.start()
    wait_for(lambda: server.started, timeout_s=60, what="the server to start")
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout=30)


def fuzz(base: str, report_dir: Path, *options: str) -> int:
    """Run schemathesis against the server; the number of cases it made. Fails with its
    report when any check failed."""
    command = [SCHEMATHESIS, "run", f"{base}/openapi.json", "--header",
               f"Authorization: Bearer {TEST_TOKEN}", "--checks", "all", "--exclude-checks",
               LEFT_OUT_CHECKS, "--exclude-path", "/api/events", "--workers", "1",
               "--request-timeout", "30", "--no-color", "--report-dir", str(report_dir),
               *options]
    # schemathesis keeps a cache of what it found in its working directory: not the checkout.
    result = subprocess.run(command, capture_output=True, text=True, timeout=1200,
                            cwd=report_dir.parent)
    output = result.stdout + result.stderr
    assert result.returncode == 0, output[-20_000:]
    cases = re.search(r"(\d+) generated", output)
    assert cases, output[-3000:]
    print(f"schemathesis: {cases.group(1)} cases, {' '.join(options)}")
    return int(cases.group(1))


def test_the_api_holds_its_contract_under_fuzzing(live_server, tmp_path):
    # A fixed seed: the fast suite fuzzes the same cases every run.
    assert fuzz(live_server, tmp_path / "report", "--max-examples", "10", "--seed", "1") > 500


@pytest.mark.slow
@pytest.mark.timeout(1500)
def test_the_api_holds_its_contract_under_ten_minutes_of_fuzzing(live_server, tmp_path):
    assert fuzz(live_server, tmp_path / "report", "--max-time", "600") > 10_000
