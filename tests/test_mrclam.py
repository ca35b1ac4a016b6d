"""Tests of lmlib.mrclam on small files in the MRCLAM format written here (the data set
itself is not shipped): frames, interpolated poses, ids, comments and bad files."""

import numpy as np
import pytest

import lmlib
from lmlib.mrclam import load_mrclam

BARCODES = """# Subject #    Barcode #
1  5
2  14
6  27
7  54
8  70
"""
LANDMARKS = """# Subject #  x [m]  y [m]  x std-dev [m]  y std-dev [m]
6  1.0  2.0  0.001  0.001
7  4.0  -1.0 0.001  0.001
8  3.0  3.0  0.001  0.001
"""
# the robot drives along x at 1 m/s and turns through +-pi between t = 2 and t = 3
TRUTH = """# Time [s]  x [m]  y [m]  orientation [rad]
0.0  0.0  0.0  0.0
1.0  1.0  0.0  0.2
2.0  2.0  0.0  3.1
3.0  3.0  0.0  -3.1
"""
MEASUREMENTS = """# Time [s]  Subject #  range [m]  bearing [rad]
0.500  27  2.0  1.0
0.5004 54  3.5  -0.3
0.500  99  1.0  0.0
1.500  14  2.5  0.1
2.500  70  3.0  0.2   # a trailing comment
5.000  27  1.0  0.0
"""


def write(folder, **files):
    for name, text in files.items():
        (folder / name).write_text(text)


@pytest.fixture
def dataset(tmp_path):
    write(tmp_path, **{"Barcodes.dat": BARCODES, "Landmark_Groundtruth.dat": LANDMARKS,
                       "Robot1_Groundtruth.dat": TRUTH, "Robot1_Measurement.dat": MEASUREMENTS})
    return tmp_path


def test_frames_group_detections_and_poses_are_interpolated(dataset):
    run = load_mrclam(dataset, 1)
    # t = 5.0 lies after the ground truth ends: dropped; 0.5 and 0.5004 are one frame
    np.testing.assert_allclose(run.times, [0.5, 1.5, 2.5])
    assert [len(m) for m in run.measurements] == [3, 1, 1]
    # x: halfway; heading: 0.1 at t = 0.5; at t = 2.5 halfway from 3.1 to -3.1 the short
    # way round, i.e. through pi (3.1 + 0.5 * (2 pi - 6.2) = pi, wrapped to -pi)
    np.testing.assert_allclose(run.poses[0], [0.5, 0.0, 0.1], atol=1e-12)
    np.testing.assert_allclose(run.poses[1], [1.5, 0.0, 1.65], atol=1e-12)
    assert abs(abs(run.poses[2, 2]) - np.pi) < 1e-9
    np.testing.assert_allclose(run.landmarks, [[1, 2], [4, -1], [3, 3]])


def test_ids_map_barcodes_to_landmarks_and_robots_to_clutter(dataset):
    run = load_mrclam(dataset, 1)
    # barcode 27 -> subject 6 -> landmark 0; 54 -> 7 -> 1; 99 unknown; 14 -> robot 2.
    # Within a frame detections are in time order (0.5004 after both at 0.500).
    np.testing.assert_array_equal(run.ids[0], [0, -1, 1])
    np.testing.assert_array_equal(run.subjects[0], [6, -1, 7])
    np.testing.assert_array_equal(run.ids[1], [-1])
    np.testing.assert_array_equal(run.subjects[1], [2])
    np.testing.assert_array_equal(run.ids[2], [2])
    np.testing.assert_allclose(run.measurements[0][2], [3.5, -0.3])


def test_camera_lag_shifts_the_pose_time(dataset):
    run = load_mrclam(dataset, 1, camera_lag=0.25)
    np.testing.assert_allclose(run.times[0], 0.5)           # the frame keeps its stamp
    np.testing.assert_allclose(run.poses[0, 0], 0.25, atol=1e-12)  # the pose is earlier


def test_a_loaded_run_feeds_calibration_and_the_mapper(dataset):
    run = load_mrclam(dataset, 1)
    floor = lmlib.calibration.association_floor(run.poses, run.measurements, run.landmarks,
                                                run.ids, lmlib.LESSON_R)
    assert 0.0 <= floor <= 1.0
    m = lmlib.map_landmarks_robust(run.poses, run.measurements, lmlib.LESSON_R)
    assert m.n_landmarks >= 1


def test_missing_folder_or_file_and_bad_rows_are_reported(tmp_path, dataset):
    with pytest.raises(FileNotFoundError, match="download"):
        load_mrclam(tmp_path / "nowhere", 1)
    with pytest.raises(FileNotFoundError):
        load_mrclam(dataset, 2)
    (dataset / "Robot1_Measurement.dat").write_text("0.5 27 2.0\n")
    with pytest.raises(ValueError, match="Robot1_Measurement.dat line 1"):
        load_mrclam(dataset, 1)
    with pytest.raises(ValueError, match="robot"):
        load_mrclam(dataset, 7)
    with pytest.raises(TypeError, match="robot"):
        load_mrclam(dataset, "1")
