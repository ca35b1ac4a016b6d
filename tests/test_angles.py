import numpy as np
import pytest

from lmlib import wrap_angle


def test_range_is_half_open_minus_pi_to_pi():
    a = np.linspace(-50.0, 50.0, 100_001)
    w = wrap_angle(a)
    assert np.all(w >= -np.pi) and np.all(w < np.pi)


def test_wrapped_angle_differs_by_whole_turns():
    a = np.linspace(-50.0, 50.0, 10_001)
    turns = (a - wrap_angle(a)) / (2 * np.pi)
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-9)


@pytest.mark.parametrize("a, expected", [
    (0.0, 0.0), (np.pi, -np.pi), (-np.pi, -np.pi), (3 * np.pi, -np.pi),
    (np.pi / 2, np.pi / 2), (2 * np.pi + 0.1, 0.1), (-2 * np.pi - 0.1, -0.1),
])
def test_known_values(a, expected):
    assert wrap_angle(a) == pytest.approx(expected, abs=1e-12)


def test_tiny_negative_angle_stays_below_pi():
    # (-1e-17 + pi) mod 2 pi rounds to pi; the result must still be in [-pi, pi).
    w = wrap_angle(-1e-17)
    assert -np.pi <= w < np.pi


def test_shape_is_preserved_and_scalar_gives_float():
    assert wrap_angle(np.zeros((3, 4))).shape == (3, 4)
    assert isinstance(wrap_angle(1.0), float)


@pytest.mark.parametrize("bad", [np.nan, [0.0, np.inf], "pi", None])
def test_bad_input_names_the_argument(bad):
    with pytest.raises(ValueError, match=r"\ba\b"):
        wrap_angle(bad)
