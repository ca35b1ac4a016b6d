import matplotlib.pyplot as plt
import numpy as np
import pytest

from lmlib import covariance_ellipse, mahalanobis2, map_landmarks, plot_map, simulate_lesson_world


@pytest.mark.parametrize("confidence, radius2", [(0.95, -2 * np.log(0.05)), (0.5, -2 * np.log(0.5))])
def test_ellipse_points_lie_on_the_confidence_contour(confidence, radius2):
    mean, cov = np.array([2.0, -1.0]), np.array([[0.5, 0.2], [0.2, 0.3]])
    pts = covariance_ellipse(mean, cov, confidence, n_points=64)
    assert pts.shape == (64, 2)
    np.testing.assert_allclose(mahalanobis2(pts - mean, cov), radius2, rtol=1e-9)
    np.testing.assert_allclose(pts[0], pts[-1], atol=1e-12)


def test_ellipse_bad_input():
    with pytest.raises(ValueError, match="cov"):
        covariance_ellipse([0, 0], [[1, 2], [2, 1]])
    with pytest.raises(ValueError, match="confidence"):
        covariance_ellipse([0, 0], np.eye(2), 1.0)


def test_plot_map_draws_everything():
    w = simulate_lesson_world(4)
    m = map_landmarks(w.poses, w.measurements, w.R)
    ax = plot_map(poses=w.poses, landmarks=w.landmarks, landmap=m, title="lesson world")
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert sorted(labels) == sorted(["robot path (known)", "95% ellipses", "true landmarks",
                                     "estimated landmarks"])
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
    assert len(ax.lines) == 1 + m.n_landmarks
    plt.close(ax.figure)
