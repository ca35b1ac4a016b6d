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


def exact_ekf_update(mu, Sigma, pose, z, R):
    """The EKF update (plain form; equal to Joseph's for the optimal gain) in 60-digit arithmetic.

    An independent route: mpmath matrices, the textbook equations, no lmlib code.
    Returns the posterior mean, shape (2,), and covariance, shape (2, 2), as floats.
    The plain form's difference I - K H cancels about log10(Sigma / R) digits, so the
    working precision grows with the prior's scale.
    """
    import mpmath as mp

    ratio = float(np.abs(Sigma).max()) / float(np.abs(np.diag(R)).min())
    with mp.workdps(60 + max(0, int(np.log10(ratio)))):
        dx, dy = mp.mpf(mu[0]) - mp.mpf(pose[0]), mp.mpf(mu[1]) - mp.mpf(pose[1])
        q = dx * dx + dy * dy
        r = mp.sqrt(q)
        H = mp.matrix([[dx / r, dy / r], [-dy / q, dx / q]])
        P, Rm = mp.matrix(np.asarray(Sigma).tolist()), mp.matrix(np.asarray(R).tolist())
        S = H * P * H.T + Rm
        K = P * H.T * S**-1
        bearing = mp.mpf(z[1]) - mp.atan2(dy, dx) + mp.mpf(pose[2])
        bearing -= 2 * mp.pi * mp.nint(bearing / (2 * mp.pi))  # wrapped into [-pi, pi]
        y = mp.matrix([mp.mpf(z[0]) - r, bearing])
        m = mp.matrix(list(mu)) + K * y
        Pn = (mp.eye(2) - K * H) * P
        return (np.array([float(m[0]), float(m[1])]),
                np.array([[float(Pn[i, j]) for j in range(2)] for i in range(2)]))
