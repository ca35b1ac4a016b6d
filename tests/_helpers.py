"""Small generators of random test inputs, shared by the test modules."""

import numpy as np


def random_spd(rng, n=2, scale=1.0, cond=10.0):
    """A random symmetric positive-definite matrix with condition number at most ``cond``."""
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    eig = scale * np.exp(rng.uniform(0.0, np.log(cond), n))
    return (Q * eig) @ Q.T


def random_pose(rng, spread=10.0):
    """A pose with position in [-spread, spread]^2 and any heading."""
    return np.array([*rng.uniform(-spread, spread, 2), rng.uniform(-np.pi, np.pi)])


HALF_FOV = np.deg2rad(70.0)


def landmark_in_view(rng, pose, r_min=1.0, r_max=8.0, half_fov=HALF_FOV):
    """A landmark at a random range and bearing in front of ``pose``."""
    r = rng.uniform(r_min, r_max)
    b = rng.uniform(-half_fov, half_fov)
    return pose[:2] + r * np.array([np.cos(pose[2] + b), np.sin(pose[2] + b)])
