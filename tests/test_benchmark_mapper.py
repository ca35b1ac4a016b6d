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


def test_the_kdtree_baseline_is_exact():
    # the baseline a user would write with scipy makes the lesson's map (it updates
    # through lmlib.ekf_update, so its means equal the scan's to round-off)
    import lmlib

    tool = load_tool()
    for seed in range(3):
        w = lmlib.make_world(150, 0.1, "random_walk", seed=seed, clutter_rate=1.0)
        a = tool.map_kdtree(w.poses, w.measurements, w.R)
        b = lmlib.map_landmarks(w.poses, w.measurements, w.R, method="scan")
        assert tool.agrees(b, a, 0, bitwise=False)
        k = len(w.poses) // 2
        first = lmlib.map_landmarks(w.poses[:k], w.measurements[:k], w.R)
        c = tool.map_kdtree(w.poses[k:], w.measurements[k:], w.R, initial=first)
        assert tool.agrees(b, c, k, bitwise=False)


@pytest.mark.slow
def test_quick_benchmark_runs_and_every_method_agrees(tmp_path, capsys):
    tool = load_tool()
    out = tmp_path / "bench.json"
    assert tool.main(["--quick", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    rows = {r["N"]: r for r in result["rows"]}
    assert sorted(rows) == [100, 1000]
    for r in rows.values():
        assert r["measurements"] > 0 and r["compiled"]["per_cpu_s"] > 0 and r["peak_bytes"] > 0
        for method in tool.METHODS:
            assert r[method]["agrees"] is True
            assert 0 < r[method]["window"] <= r["measurements"]
    assert result["compile"]["first_call_empty_cache"]["cpu_s"] > 0
    text = capsys.readouterr().out
    assert "compiled / scan" in text and "wrote" in text


def test_committed_results_cover_the_issue():
    from lmlib.data import load_json

    result = load_json("mapper_scaling.json")
    assert result["command"] == "python tools/benchmark_mapper.py"
    rows = {r["N"]: r for r in result["rows"]}
    assert sorted(rows) == [100, 1000, 10000, 100000]
    for r in rows.values():
        for method in ("indexed", "scan", "kdtree", "loop"):
            assert r[method] is None or r[method]["agrees"] is True
    for method in ("indexed", "scan", "kdtree", "loop"):
        assert rows[1000][method] is not None
    assert set(result["compile"]) == {"first_call_empty_cache", "first_call_cached"}
    # issue 24: the frames, the floor, the break-even and the first call are measured
    for r in rows.values():
        assert set(r["frames"]) == {"original", "utm", "rotated", "utm_rotated"}
        # The committed figures, not a timing taken here: the compiled loop alone cannot be
        # slower than the whole call that contains it.
        assert r["compiled"]["kernel_per_cpu_s"] >= r["compiled"]["per_cpu_s"]
    first = result["first_call_lesson_world"]
    assert first["empty_cache"]["measurements"] == 106
    assert first["read_only_nobody"]["compiled_second_process"]["map_cpu_s"] > 0
    assert result["break_even"]["rows"]
    # issue 23: the compiled rate with a noise model for R, beside the matrix's, per N
    for r in rows.values():
        model = r["compiled_noise_model"]
        assert model["per_cpu_s"] > 0
        assert model["matrix_rate_over_this"] == pytest.approx(
            r["compiled"]["per_cpu_s"] / model["per_cpu_s"])
    assert "max_matrix_over_noise_model_rate" in result["targets"]
    # issue 24 item 3: the default given the flat form, beside the list of scans, in the
    # original frame and in UTM coordinates, and the floor it is compared with
    for r in rows.values():
        flat = r["compiled_flat"]
        assert flat["per_cpu_s"] > 0
        assert r["compiled"]["kernel_per_cpu_s"] >= flat["per_cpu_s"]
        assert flat["list_cpu_over_this"] == pytest.approx(
            r["compiled"]["cpu_s"] / flat["cpu_s"])
        assert r["frames"]["utm"]["flat_per_cpu_s"] > 0
    for key in ("min_flat_rate_1e3_to_1e5_per_cpu_s", "max_over_min_flat_rate_1e3_to_1e5",
                "max_original_over_utm_flat_rate", "min_kernel_rate_1e3_to_1e5_per_cpu_s"):
        assert result["targets"][key] > 0
    assert result["targets"]["target_rate_per_cpu_s"] == 3e6


def test_the_kdtree_baseline_rebuilds_only_when_the_map_changed_enough(monkeypatch):
    # a careful user's tree: not one build per scan (the old baseline mostly timed builds)
    import lmlib

    tool = load_tool()
    builds = []
    real = tool.cKDTree
    monkeypatch.setattr(tool, "cKDTree", lambda pts: builds.append(len(pts)) or real(pts))
    w = lmlib.make_world(300, 0.05, "lawnmower", seed=1)
    m = tool.map_kdtree(w.poses, w.measurements, w.R)
    assert tool.agrees(lmlib.map_landmarks(w.poses, w.measurements, w.R, method="scan"), m, 0,
                       bitwise=False)
    assert 0 < len(builds) < len(w.poses) / 4
