"""The compiled mapper (the default) gives the map of ``scan`` bit for bit, and of ``loop`` to round-off.

* On many seeded random worlds (dense and sparse, three path shapes, clutter,
  missed detections, a full-circle sensor whose bearings wrap, a correlated R,
  other gates and initial spreads): means, covariances, counts and associations
  bit-for-bit equal to ``method="scan"``, and equal associations and counts,
  means to round-off, against the lesson's loop.
* Continuing from a map (``initial=``) gives the map of one uninterrupted run.
* Importing lmlib imports neither numba nor the compiled module; a read-only
  package directory still runs the compiled mapper.
"""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_mapper_indexed import LOOP_WORLDS, WORLDS, assert_bitwise_equal, assert_same_up_to_roundoff

from lmlib import LESSON_R, LandmarkMap, make_world, map_landmarks
from lmlib.mapper import _map_compiled, check_scans

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("n, density, path, extra", WORLDS)
def test_compiled_equals_scan_bit_for_bit(n, density, path, extra, seed):
    w = make_world(n, density, path, seed=200 + seed, **extra)
    a = map_landmarks(w.poses, w.measurements, w.R, method="compiled")
    b = map_landmarks(w.poses, w.measurements, w.R, method="scan")
    assert a.n_landmarks > 10 and w.n_measurements > 100
    assert_bitwise_equal(a, b)


@pytest.mark.parametrize("gate, sigma0", [(9.21, 1.5), (2.0, 0.3), (40.0, 3.0), (9.21, 0.05)])
def test_compiled_equals_scan_for_other_gates_and_initial_spreads(gate, sigma0):
    for seed in range(3):
        w = make_world(150, 0.05, "random_walk", seed=seed, clutter_rate=0.5)
        a = map_landmarks(w.poses, w.measurements, w.R, gate, sigma0, method="compiled")
        b = map_landmarks(w.poses, w.measurements, w.R, gate, sigma0, method="scan")
        assert_bitwise_equal(a, b)


@pytest.mark.parametrize("lam_small", [1e-6, 0.01, 0.14, 2.25, 100.0])
def test_any_split_between_the_two_grids_gives_the_same_map(lam_small):
    # the narrow grid's threshold changes only how many d^2 are evaluated
    w = make_world(300, 0.1, "lawnmower", seed=7, clutter_rate=1.0)
    P, scans = check_scans(w.poses, w.measurements)
    stats = {}
    a = _map_compiled(P, scans, w.R, 9.21, 2.25, lam_small=lam_small, stats=stats)
    assert_bitwise_equal(a, map_landmarks(w.poses, w.measurements, w.R, method="scan"))
    assert 0 < stats["d2_evaluations"] <= stats["visited"]


def test_the_index_prunes():
    # evidence that the grids do their job: a few d^2 per measurement, not the map size
    w = make_world(2000, 0.05, "lawnmower", seed=1)
    P, scans = check_scans(w.poses, w.measurements)
    stats = {}
    m = _map_compiled(P, scans, w.R, 9.21, 2.25, stats=stats)
    assert m.n_landmarks > 2000
    assert stats["d2_evaluations"] < 10 * w.n_measurements


@pytest.mark.parametrize("n, density, path, extra", LOOP_WORLDS)
def test_compiled_equals_the_lessons_loop(n, density, path, extra):
    w = make_world(n, density, path, seed=6, **extra)
    a = map_landmarks(w.poses, w.measurements, w.R, method="compiled")
    b = map_landmarks(w.poses, w.measurements, w.R, method="loop")
    assert a.n_landmarks > 5
    assert_same_up_to_roundoff(a, b)


@pytest.mark.parametrize("method", ["compiled", "indexed", "scan", "loop"])
def test_continuing_from_a_map_equals_one_run(method):
    w = make_world(120, 0.05, "arc", seed=3, clutter_rate=0.5)
    k = len(w.poses) // 2
    first = map_landmarks(w.poses[:k], w.measurements[:k], w.R, method=method)
    both = map_landmarks(w.poses[k:], w.measurements[k:], w.R, method=method, initial=first)
    whole = map_landmarks(w.poses, w.measurements, w.R, method=method)
    assert_bitwise_equal(both, whole)


def test_initial_is_checked():
    w = make_world(50, 0.05, "arc", seed=3)
    with pytest.raises(TypeError, match="initial"):
        map_landmarks(w.poses, w.measurements, w.R, initial=(np.zeros((1, 2)),))
    bad = LandmarkMap(np.zeros((2, 2)), np.stack([np.eye(2)] * 3), np.ones(2, int), [])
    with pytest.raises(ValueError, match="initial.covs"):
        map_landmarks(w.poses, w.measurements, w.R, initial=bad)


def test_empty_and_tiny_runs():
    m = map_landmarks(np.zeros((3, 3)), [np.zeros((0, 2))] * 3, LESSON_R)
    assert m.n_landmarks == 0 and len(m.associations) == 3
    m = map_landmarks(np.zeros((0, 3)), [], LESSON_R)
    assert m.n_landmarks == 0 and m.associations == []
    # more landmarks than the first storage block (64): the storage grows between calls
    z = np.column_stack([np.full(200, 5.0), np.linspace(-1, 1, 200)])
    poses = np.column_stack([np.arange(200.0) * 100, np.zeros(200), np.zeros(200)])
    m = map_landmarks(poses, list(z[:, None, :]), LESSON_R)
    assert m.n_landmarks == 200
    assert_bitwise_equal(m, map_landmarks(poses, list(z[:, None, :]), LESSON_R, method="scan"))


def _run(code, **env):
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=os.environ | env, cwd=ROOT, timeout=600)


def test_importing_lmlib_compiles_nothing():
    out = _run("import sys, lmlib, lmlib.mapper, lmgrade; "
               "print('numba' in sys.modules, 'lmlib._compiled' in sys.modules)")
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "False"]


NO_CACHE = {  # how a subprocess loses every numba cache location
    # as root every directory is writable, so take numba's list of locations away
    True: "import numba.core.caching as c; c.CacheImpl._locator_classes = []; ",
    # otherwise: a read-only copy, and HOME and NUMBA_CACHE_DIR under a plain file
    False: "",
}


def test_a_read_only_copy_without_any_cache_location_still_maps():
    # numba.njit(cache=True) raises "no locator available" at decoration time when no
    # cache location is writable: lmlib then compiles the kernels in memory instead.
    import shutil
    import tempfile

    top = Path(tempfile.mkdtemp(prefix="lmlib-ro-"))
    try:
        shutil.copytree(ROOT / "lmlib", top / "lmlib",
                        ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
        (top / "file").write_text("")
        for d, _, files in os.walk(top / "lmlib"):
            os.chmod(d, 0o555)
            for f in files:
                os.chmod(os.path.join(d, f), 0o444)
        code = (NO_CACHE[os.geteuid() == 0]
                + f"import sys; sys.path.insert(0, {str(top)!r}); import lmlib, numpy as np; "
                f"assert lmlib.__file__.startswith({str(top)!r}), lmlib.__file__; "
                "w = lmlib.make_world(60, 0.05, 'arc', seed=1); "
                "a = lmlib.map_landmarks(w.poses, w.measurements, w.R, method='compiled'); "
                "b = lmlib.map_landmarks(w.poses, w.measurements, w.R, method='scan'); "
                "import lmlib._compiled as k; "
                "print(np.array_equal(a.means, b.means), type(k.map_run._cache).__name__)")
        env = {"NUMBA_CACHE_DIR": str(top / "file" / "cache"), "HOME": str(top / "file"),
               "TMPDIR": str(top / "file")}  # no private cache directory either
        out = _run(code, **env)
        assert out.returncode == 0, out.stderr
        assert out.stdout.split() == ["True", "NullCache"]
        assert not list(top.rglob("*.nbi"))  # nothing was written
    finally:
        for d, _, _ in os.walk(top):
            os.chmod(d, 0o755)
        shutil.rmtree(top)


def test_a_read_only_copy_uses_numba_cache_dir(tmp_path):
    # the documented way to keep the cache for a read-only install: NUMBA_CACHE_DIR
    code = ("import lmlib, numpy as np; w = lmlib.make_world(40, 0.05, 'arc', seed=1); "
            "lmlib.map_landmarks(w.poses, w.measurements, w.R, method='compiled')")
    out = _run(code, NUMBA_CACHE_DIR=str(tmp_path))
    assert out.returncode == 0, out.stderr
    assert list(tmp_path.rglob("*map_run*.nbi"))


def moved_poses(P, shift=(0.0, 0.0), angle=0.0):
    """Poses of the same run in another frame: rotated by ``angle`` about the origin, then shifted.

    The measurements are relative to the robot, so they stay as they are.
    """
    c, s = np.cos(angle), np.sin(angle)
    Q = np.empty_like(P)
    Q[:, 0] = c * P[:, 0] - s * P[:, 1] + shift[0]
    Q[:, 1] = s * P[:, 0] + c * P[:, 1] + shift[1]
    Q[:, 2] = P[:, 2] + angle
    return Q


UTM = (5e5, 5e6)  # a UTM-like position, metres
FRAMES = {"translated": dict(shift=UTM), "rotated": dict(angle=0.7),
          "both": dict(shift=UTM, angle=-2.0)}


def _lesson_world():
    from lmlib import simulate_lesson_world

    return simulate_lesson_world(seed=4)


@pytest.mark.parametrize("world", [_lesson_world,
                                   lambda: make_world(1500, 0.05, "lawnmower", seed=2,
                                                      clutter_rate=0.5)],
                         ids=["lesson", "random"])
def test_the_cost_per_measurement_does_not_depend_on_the_frame(world):
    # The landmarks the grids visit (a counter of the kernel, not a timing) are the
    # same for the world far from the origin or rotated, within a few percent (a
    # rotation moves the cell borders); the map there equals the full scan's.
    w = world()
    P, scans = check_scans(w.poses, w.measurements)
    base = {}
    _map_compiled(P, scans, w.R, 9.21, 2.25, stats=base)
    for frame in FRAMES.values():
        Q = moved_poses(w.poses, **frame)
        stats = {}
        a = _map_compiled(Q, scans, w.R, 9.21, 2.25, stats=stats)
        assert stats["visited"] <= 1.1 * base["visited"] + 10, (frame, stats, base)
        assert stats["d2_evaluations"] <= 1.1 * base["d2_evaluations"] + 10
        b = map_landmarks(Q, w.measurements, w.R, method="scan")
        assert a.counts.tolist() == b.counts.tolist()
        for x, y in zip(a.associations, b.associations):
            np.testing.assert_array_equal(x, y)
        # the means are those of the scan to the rounding of coordinates near 5e6 m
        np.testing.assert_allclose(a.means, b.means, rtol=0, atol=1e-8)
        np.testing.assert_allclose(a.covs, b.covs, rtol=1e-9, atol=1e-15)


def test_a_small_run_with_the_default_pays_no_compilation():
    # the lesson's world in a fresh process: the default maps it without numba
    # (the old default imported numba and compiled or loaded every kernel)
    code = ("import sys, lmlib; w = lmlib.simulate_lesson_world(seed=4); "
            "m = lmlib.map_landmarks(w.poses, w.measurements, w.R); "
            "print(m.n_landmarks, 'numba' in sys.modules)")
    out = _run(code)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["7", "False"]


def test_the_default_method_follows_the_size_of_the_work():
    from lmlib import mapper

    loaded = mapper._kernels_loaded()
    assert mapper.default_method(10**6) == "compiled"
    assert mapper.default_method(50, n_initial=10**6) == "compiled"
    assert mapper.default_method(106) == ("compiled" if loaded else "scan")
    map_landmarks(np.zeros((1, 3)), [np.array([[3.0, 0.0]])], LESSON_R, method="compiled")
    assert mapper._kernels_loaded() and mapper.default_method(106) == "compiled"


def test_the_default_gives_the_same_map_whichever_method_it_picks():
    from lmlib import mapper, simulate_lesson_world

    w = simulate_lesson_world(seed=4)
    picked = mapper.default_method(w.n_measurements)
    a = map_landmarks(w.poses, w.measurements, w.R)
    for method in ("compiled", "scan"):
        assert_bitwise_equal(a, map_landmarks(w.poses, w.measurements, w.R, method=method))
    assert picked in ("compiled", "scan")


def test_a_read_only_install_without_a_writable_home_caches_in_a_private_directory():
    # numba finds no location (as root every directory is writable, so numba's own
    # locations are taken away, all but NUMBA_CACHE_DIR's, which lmlib sets): the
    # kernels go to a directory of this user's own under TMPDIR, and a second
    # process loads them from there.
    import tempfile

    tmp = Path(tempfile.mkdtemp(prefix="lmlib-tmpdir-"))
    try:
        hide = ("import numba.core.caching as c; "
                "c.CacheImpl._locator_classes = [c.UserProvidedCacheLocator]; ")
        code = (hide + "import lmlib, lmlib._compiled as k; w = lmlib.make_world(40, 0.05, 'arc', "
                "seed=1); lmlib.map_landmarks(w.poses, w.measurements, w.R, method='compiled'); "
                "print(type(k.map_run._cache).__name__, k.map_run._cache_hits.total())")
        env = {"TMPDIR": str(tmp), "NUMBA_CACHE_DIR": ""}
        first, second = _run(code, **env), _run(code, **env)
        assert first.returncode == 0 and second.returncode == 0, first.stderr + second.stderr
        private = tmp / f"lmlib-numba-cache-{os.geteuid()}"
        assert first.stdout.split()[0] == "FunctionCache"
        assert list(private.rglob("*map_run*.nbi"))
        assert (private.stat().st_mode & 0o777) == 0o700
        assert int(second.stdout.split()[1]) >= 1  # loaded from the cache, not compiled
    finally:
        import shutil

        shutil.rmtree(tmp)


def test_a_private_cache_directory_others_can_write_is_refused(monkeypatch, tmp_path):
    import tempfile

    from lmlib import _compiled

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    path = tmp_path / f"lmlib-numba-cache-{os.geteuid()}"
    assert _compiled._private_cache_dir() == str(path)
    path.chmod(0o777)  # another user could plant executable cache files here
    assert _compiled._private_cache_dir() is None
    path.rmdir()
    path.symlink_to(tmp_path)  # nor is a link accepted in its place
    assert _compiled._private_cache_dir() is None
