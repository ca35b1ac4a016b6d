"""The mapper benchmark runs end to end (``--quick``), and its committed results are whole."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def load_tool():
    spec = importlib.util.spec_from_file_location("benchmark_mapper",
                                                  ROOT / "tools" / "benchmark_mapper.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_window_start_finds_the_shortest_suffix():
    tool = load_tool()
    counts = np.array([3, 0, 2, 5, 1])
    assert tool.window_start(counts, None) == 0
    assert tool.window_start(counts, 1) == 4
    assert tool.window_start(counts, 6) == 3   # 5 + 1
    assert tool.window_start(counts, 7) == 2   # 2 + 5 + 1 = 8 >= 7
    assert tool.window_start(counts, 100) == 0


@pytest.mark.slow
def test_quick_benchmark_runs_and_every_method_agrees(tmp_path, capsys):
    tool = load_tool()
    out = tmp_path / "bench.json"
    assert tool.main(["--quick", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    rows = {r["N"]: r for r in result["rows"]}
    assert sorted(rows) == [100, 1000]
    for r in rows.values():
        assert r["measurements"] > 0 and r["indexed_per_s"] > 0 and r["peak_mb"] > 0
        for method in ("loop", "scan"):
            assert r[method]["agrees"] is True
            assert 0 < r[method]["window"] <= r["measurements"]
    assert rows[1000]["loop"]["speedup"] > 1.0  # even --quick shows the loop is slower
    text = capsys.readouterr().out
    assert "x loop" in text and "wrote" in text


def test_committed_results_cover_the_issue():
    path = ROOT / "benchmarks" / "mapper_scaling.json"
    result = json.loads(path.read_text())
    assert result["command"] == "python tools/benchmark_mapper.py"
    rows = {r["N"]: r for r in result["rows"]}
    assert sorted(rows) == [100, 1000, 10000, 100000]
    for r in rows.values():
        for method in ("loop", "scan"):
            assert r[method] is None or r[method]["agrees"] is True
    assert rows[1000]["loop"] is not None
