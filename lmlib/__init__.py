"""lmlib: the reference library of the course *Feature-based (landmark) mapping*.

One module per concept, each holding the equations of one chapter:

===========================  =================================================
module                       what it holds
===========================  =================================================
:mod:`lmlib.angles`          ``wrap_angle``
:mod:`lmlib.sensor`          the range-bearing model ``h`` and its inverse ``g``
:mod:`lmlib.jacobians`       ``H = dh/dm`` and ``G_x``, ``G_z`` of the inverse
:mod:`lmlib.ekf`             the per-landmark EKF update (Joseph form)
:mod:`lmlib.gating`          Mahalanobis d^2 and the chi-square gate
:mod:`lmlib.initialization`  a new landmark from one measurement
:mod:`lmlib.association`     nearest neighbour with a gate
:mod:`lmlib.fusion`          fusing two estimates; are they one landmark?
:mod:`lmlib.maptypes`        the map type ``LandmarkMap`` and the run's input checks
:mod:`lmlib.mapper`          the lesson's mapper, ``map_landmarks`` (compiled by default)
:mod:`lmlib.spatial_index`   the grid index that makes association exact and fast
:mod:`lmlib.robust`          the mapper with map management, ``map_landmarks_robust``
:mod:`lmlib.metrics`         scoring a map against ground truth; the oracle mapper
:mod:`lmlib.worlds`          the lesson's world and random worlds
:mod:`lmlib.plotting`        covariance ellipses and map plots
:mod:`lmlib.scenario`        the shared scenario/map files of the other-language labs
:mod:`lmlib.streaming`       a single-landmark streaming EKF
:mod:`lmlib.noise`           measurement-noise models: R that depends on the measurement
:mod:`lmlib.realistic`       a simulator with a real camera's noise (correlated, heavy-tailed)
:mod:`lmlib.calibration`     calibrating noise against known landmarks; NIS/NEES consistency
:mod:`lmlib.mrclam`          a loader for the UTIAS MRCLAM data format
===========================  =================================================
"""

from . import scenario, streaming
from .angles import wrap_angle
from .association import Innovations, associate, innovations
from .ekf import EKFUpdate, ekf_update
from .fusion import difference_d2, fuse_gaussians
from .gating import chi2_gate, mahalanobis2
from .initialization import init_landmark, init_landmark_isotropic
from .jacobians import InverseJacobians, inverse_jacobians, landmark_jacobian
from .mapper import LESSON_GATE, LESSON_SIGMA0, LandmarkMap, map_landmarks
from .metrics import MapMetrics, map_metrics, oracle_map
from .plotting import covariance_ellipse, plot_map
from .robust import ROBUST, MapperOptions, map_landmarks_robust
from .sensor import inverse_range_bearing, range_bearing
from .worlds import (
    LESSON_FOV,
    LESSON_LANDMARKS,
    LESSON_MAX_RANGE,
    LESSON_R,
    World,
    make_world,
    simulate_lesson_world,
)

__all__ = [
    "associate", "chi2_gate", "EKFUpdate", "Innovations", "InverseJacobians",
    "covariance_ellipse", "difference_d2", "ekf_update", "fuse_gaussians",
    "init_landmark", "init_landmark_isotropic", "innovations", "inverse_jacobians",
    "inverse_range_bearing", "landmark_jacobian", "LandmarkMap", "LESSON_FOV", "LESSON_GATE",
    "LESSON_LANDMARKS", "LESSON_MAX_RANGE", "LESSON_R", "LESSON_SIGMA0", "mahalanobis2",
    "make_world", "map_landmarks", "map_landmarks_robust", "map_metrics", "MapMetrics",
    "MapperOptions", "oracle_map", "plot_map", "range_bearing", "ROBUST", "scenario",
    "simulate_lesson_world", "streaming", "World", "wrap_angle",
    "calibrate_noise", "calibration", "consistency_report", "ConsistencyReport",
    "make_realistic_world", "mrclam", "noise", "noise_covariance", "NoiseCalibration",
    "RangeDependentNoise", "realistic", "RealisticWorld", "sensor_options", "TabulatedNoise",
]
# Real sensors (issue 23): noise models, the realistic simulator, calibration, the loader.
from . import calibration, mrclam, noise, realistic  # noqa: E402
from .calibration import (  # noqa: E402
    ConsistencyReport,
    NoiseCalibration,
    calibrate_noise,
    consistency_report,
)
from .noise import RangeDependentNoise, TabulatedNoise, noise_covariance  # noqa: E402
from .realistic import RealisticWorld, make_realistic_world  # noqa: E402
from .robust import sensor_options  # noqa: E402

__version__ = "0.1.0"
