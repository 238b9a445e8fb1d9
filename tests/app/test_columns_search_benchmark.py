"""benchmarks/server.py's runs-table search case on a small table: every query answers,
matches what the generated runs hold, and is timed beside the unfiltered first page."""

from __future__ import annotations

from pathlib import Path

from conftest import load_script

ROOT = Path(__file__).resolve().parents[2]  # the repository: tests/app/ is two down


def test_the_search_case_times_each_query_against_the_first_page():
    bench = load_script(ROOT / "benchmarks" / "server.py", "bench_server_search")
    rows = bench.search_case(200, curve_points=3, repeats=1)
    names = [name for name, *_ in rows]
    assert names[0] == "first page of 200 runs, unfiltered (ms)"
    # A quarter of the runs are BC and about half score over 50 (uniform on 0-100).
    filtered = next(name for name in names if name.startswith("filter algo = bc"))
    matched = int(filtered.split(": ")[1].split(" ")[0])
    assert 10 <= matched <= 40, filtered
    assert any(name.startswith("the same, sorted by -algo_config.lr") for name in names)
    assert names[-1] == "all runs sorted by -score_late (curves): 200 match (ms)"
    for _, ours, base, ratio in rows:
        assert float(ours) > 0 and float(base) > 0
        assert abs(float(ratio) - float(ours) / float(base)) < 0.01 + 0.01 * float(ratio)
