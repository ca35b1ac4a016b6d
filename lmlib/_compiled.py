r"""The compiled kernels of the exact mapper (``map_landmarks(method="compiled")``).

The whole run of the lesson's mapper, every scan and every measurement, in one
numba-compiled loop: the same decisions as ``method="scan"`` and the same
update arithmetic, operation for operation, so the map is the same bit for bit
(see :mod:`lmlib.mapper` for the one documented exception).

Numba cannot call the numpy homes of the formulas (:func:`lmlib.angles.wrap_angle`,
:func:`lmlib.sensor.inverse_range_bearing`, :func:`lmlib.jacobians.landmark_jacobian`,
:func:`lmlib.ekf.ekf_update`, :func:`lmlib.gating.mahalanobis2`,
:func:`lmlib.spatial_index.gate_radius`), so each scalar copy below is named
after its home and ``tests/test_compiled.py`` checks every copy against its
home on many inputs, in one table-driven test.

Importing this module compiles nothing: the functions are compiled on their
first call, and with ``cache=True`` the machine code is written to numba's
cache (``NUMBA_CACHE_DIR`` if set, else ``__pycache__`` next to this file, else
numba's user-wide cache directory), so later processes load it in a fraction of
a second.  A read-only install used by someone without a writable home gets a
private cache directory of that user's under the temporary directory
(:func:`_private_cache_dir`); where no location is writable at all (a
read-only sandbox), the kernels are compiled in memory instead.

The passes
----------
:func:`inverse_all` computes every ``g(x, z)`` (and the box the grids cover),
:func:`radii_all` every measurement's two query radii; :func:`map_run` then
does the dependent work, measurement after measurement.  Work that depends on
the measurement alone is kept out of that loop: there it would wait at the head
of each measurement's chain of dependent steps, while in a pass of its own the
iterations overlap.

The index
---------
Two uniform grids over the region where measurements put landmarks (points
outside it are clamped to the border cells, which keeps every query exact):
landmarks whose covariance has largest eigenvalue above ``lam_small`` live in
the *wide* grid, queried with the gate radius for the largest eigenvalue ever
stored (:math:`\sigma_0^2` in the lesson's mapper); the others, most of the map
once landmarks have been seen twice, live in the *narrow* grid, queried with
the much smaller radius for ``lam_small``.  Every landmark thus lies in a grid
whose radius bounds its own covariance, so the proof of
:mod:`lmlib.spatial_index` holds for each of them, and a candidate must also lie
inside the disc before its :math:`d^2` is computed.
"""

from __future__ import annotations

import math
import os
import stat
import tempfile

import numba
import numpy as np


def _private_cache_dir():
    """A cache directory of this user's own under the temporary directory, or None.

    The fallback for a read-only install used by someone whose home is not
    writable either (a grader account, ``nobody``): numba finds no cache location
    there and would compile the kernels again in every process.  numba's cache
    files are executable code, so the directory is used only if it belongs to
    this user and nobody else can write to it (another user could otherwise plant
    a cache in a shared temporary directory).
    """
    uid = os.geteuid() if hasattr(os, "geteuid") else 0
    path = os.path.join(tempfile.gettempdir(), f"lmlib-numba-cache-{uid}")
    try:
        os.makedirs(path, mode=0o700, exist_ok=True)
        st = os.lstat(path)
        if (not stat.S_ISDIR(st.st_mode) or st.st_uid != uid or st.st_mode & 0o022
                or not os.access(path, os.W_OK | os.X_OK)):
            return None
    except OSError:
        return None
    return path


def _jit(fn):
    """``numba.njit(cache=True)`` where numba finds a writable cache location, else in memory.

    numba's own order: ``NUMBA_CACHE_DIR``, ``__pycache__`` next to this file, the
    user's cache directory (``~/.cache/numba``).  Where none is writable, the
    kernels are cached in :func:`_private_cache_dir`; where that fails too, they
    are compiled in memory in every process.
    """
    try:
        return numba.njit(cache=True)(fn)
    except RuntimeError:  # numba: "cannot cache function ...: no locator available"
        pass
    private = _private_cache_dir()
    if private is not None and not numba.config.CACHE_DIR:
        # numba reads CACHE_DIR when the decorator picks the cache location: set it
        # for this decoration only, so other packages' caches are not moved.
        numba.config.CACHE_DIR = private
        try:
            return numba.njit(cache=True)(fn)
        except RuntimeError:
            pass
        finally:
            numba.config.CACHE_DIR = ""
    return numba.njit(cache=False)(fn)


_PI = math.pi
_TWO_PI = 2.0 * math.pi
#: The relative inflation of lmlib.spatial_index.SAFETY (restated: numba reads globals
#: as compile-time constants, and tests/test_compiled.py checks the two agree).
_SAFETY = 1e-6
#: lmlib.ekf.WIDE_PRIOR (restated; checked too).
_WIDE_PRIOR = 1e6
#: lmlib.mapper._Q_MIN, the square of MIN_RANGE (restated for the same reason; checked too).
_Q_MIN = 1e-200


@_jit
def wrap(a):
    """Copy of :func:`lmlib.angles._wrap` (the home of :func:`lmlib.angles.wrap_angle`) for one float."""
    t = a + _PI
    # For t in [0, 2 pi), ``t % 2 pi`` is t itself, exactly (fmod of a smaller
    # non-negative number returns it unchanged): skip the fmod, the dearest step
    # here, and subtract pi from the same t.  Bit for bit the same as the home.
    if 0.0 <= t < _TWO_PI:
        w = t - _PI
    else:
        w = t % _TWO_PI - _PI
    if w >= _PI:
        w -= _TWO_PI
    return w


@_jit
def inverse_model(px, py, th, r, phi):
    """Copy of :func:`lmlib.sensor._inverse`: ``g(x, z)``."""
    heading = th + phi
    return px + r * math.cos(heading), py + r * math.sin(heading)


@_jit
def landmark_jacobian(dx, dy):
    """Copy of :func:`lmlib.jacobians._H`: the entries of H from the offsets ``mu - (x, y)``."""
    q = dx * dx + dy * dy
    r = math.sqrt(q)
    return dx / r, dy / r, -dy / q, dx / q


@_jit
def max_eigenvalue(a, b, c):
    """Copy of :func:`lmlib.spatial_index.max_eigenvalue` for ``[[a, b], [b, c]]``."""
    return 0.5 * (a + c) + math.hypot(0.5 * (a - c), b)


@_jit
def max_eigenvalue_fast(a, b, c):
    r""":func:`max_eigenvalue` with ``sqrt(h^2 + b^2)`` for the ``hypot`` (a few ulps from it).

    The map loop's bound on a landmark's covariance: glibc's correctly rounded
    ``hypot`` costs several times a square root, and the bound needs no last
    bit (it feeds :func:`gate_radius`, which inflates it by ``_SAFETY`` = 1e-6,
    and the choice of grid, which any consistent value keeps exact).  Falls back
    to ``hypot`` where the squares overflow.
    """
    h = 0.5 * (a - c)
    s = math.sqrt(h * h + b * b)
    if s == np.inf:
        s = math.hypot(h, b)
    return 0.5 * (a + c) + s


@_jit
def gate_radius(r, lam, gate, R_rr, R_bb):
    """Copy of :func:`lmlib.spatial_index.gate_radius` (same inflation by SAFETY)."""
    g = gate * (1.0 + _SAFETY)
    lam = lam * (1.0 + _SAFETY)
    a = math.sqrt(g * (lam + R_rr))
    t0, t1 = max(r - a, 0.0), r + a
    gb = g * R_bb
    if gb >= 4.0:
        phi = 4.0 * t1
    else:
        t_star = math.sqrt(g * lam / (4.0 - gb))
        if t1 <= t_star:
            phi = 4.0 * t1
        elif t0 >= t_star:
            phi = max(g * (lam / t0 + R_bb * t0), g * (lam / t1 + R_bb * t1))
        else:
            phi = max(4.0 * t_star, g * (lam / t1 + R_bb * t1))
    return math.sqrt(a * a + r * phi) * (1.0 + _SAFETY)


@_jit
def d2_2x2(y0, y1, S00, S01, S11):
    """Copy of :func:`lmlib.gating._d2_2x2`."""
    det = S00 * S11 - S01 * S01
    return (S11 * y0 * y0 - 2.0 * S01 * y0 * y1 + S00 * y1 * y1) / det


@_jit
def innovation_terms(px, py, z0, mx, my, s00, s01, s11, R00, R01, R11):
    r"""The terms of :func:`lmlib.association._innovation_terms` for one landmark, but ``y_b``.

    Returns ``(dx, dy, r, h00, h01, h10, h11, y_r, p00, p01, p10, p11, S_rr, S_rb, S_bb)``:
    the offset ``mu - (x, y)``, its length, H, the range innovation,
    :math:`\boldsymbol{\Sigma}\mathbf{H}^\top` (``p01`` = row 0, column 1) and S.
    :func:`lmlib.ekf._update_floats` forms the same products in the same order
    (its ``P = Sigma H^T`` is this one), so :func:`d2_within` and the update
    of the chosen landmark (:func:`ekf_finish`) share them instead of computing
    them twice; the caller checks the mean is not on the sensor.
    """
    dx = mx - px
    dy = my - py
    h00, h01, h10, h11 = landmark_jacobian(dx, dy)
    r = math.sqrt(dx * dx + dy * dy)
    y_r = z0 - r
    p00, p01 = s00 * h00 + s01 * h01, s00 * h10 + s01 * h11
    p10, p11 = s01 * h00 + s11 * h01, s01 * h10 + s11 * h11
    S_rr = h00 * p00 + h01 * p10 + R00
    S_bb = h10 * p01 + h11 * p11 + R11
    S_rb = 0.5 * ((h00 * p01 + h01 * p11) + (h10 * p00 + h11 * p10)) + R01
    return dx, dy, r, h00, h01, h10, h11, y_r, p00, p01, p10, p11, S_rr, S_rb, S_bb


@_jit
def d2(px, py, th, z0, z1, mx, my, s00, s01, s11, R00, R01, R11):
    r"""Copy of the d^2 of :func:`lmlib.association.innovations` for one landmark.

    The operations of :func:`lmlib.association._innovation_terms` and
    :func:`lmlib.gating._d2_2x2` in the same order (so the value is the same bit
    for bit, except where ``atan2`` and ``np.arctan2`` differ in the last bit);
    ``inf`` for a mean within ``lmlib.mapper.MIN_RANGE`` of the sensor.
    """
    dx = mx - px
    dy = my - py
    if dx * dx + dy * dy < _Q_MIN:  # on or next to the sensor: unobservable
        return np.inf
    t = innovation_terms(px, py, z0, mx, my, s00, s01, s11, R00, R01, R11)
    y_b = wrap(z1 - math.atan2(dy, dx) + th)
    return d2_2x2(t[7], y_b, t[12], t[13], t[14])


#: The range pre-test's margins (see :func:`d2_within`): it rejects only when the
#: range alone puts d^2 above ``gate (1 + _PRE_MARGIN)`` and S is far from singular.
_PRE_MARGIN = 2.0 ** -20
_PRE_COND = 2.0 ** -10


@_jit
def d2_given(th, z1, dx, dy, y_r, S_rr, S_rb, S_bb, gate):
    r"""d^2 and y_b from :func:`innovation_terms`, or ``(inf, 0)`` by the range pre-test.

    The pre-test of :func:`d2_within` (which see), then ``atan2`` and the closed form.
    """
    if (y_r * y_r > gate * (1.0 + _PRE_MARGIN) * S_rr
            and S_rr * S_bb - S_rb * S_rb >= _PRE_COND * (S_rr * S_bb)):
        return np.inf, 0.0
    y_b = wrap(z1 - math.atan2(dy, dx) + th)
    return d2_2x2(y_r, y_b, S_rr, S_rb, S_bb), y_b


@_jit
def d2_within(px, py, th, z0, z1, mx, my, s00, s01, s11, R00, R01, R11, gate):
    r""":func:`d2` and the bearing innovation, or ``inf`` where the range alone exceeds the gate.

    Returns ``(d2, y_b)``.  The same operations as :func:`d2` in the same order,
    so where it returns a d^2 it is :func:`d2`'s bit for bit; before the
    ``atan2`` (the dearest step), it returns ``(inf, 0)`` when

    .. math:: y_r^2 > g\,(1 + 2^{-20})\, S_{rr}
              \quad\text{and}\quad \det S \ge 2^{-10} S_{rr} S_{\beta\beta}.

    Why that never rejects a landmark the full test accepts: for any SPD S,
    :math:`\mathbf{y}^\top\mathbf{S}^{-1}\mathbf{y} \ge y_r^2 / S_{rr}` whatever
    :math:`y_\beta` (the minimum over :math:`y_\beta` is the Schur complement),
    so the exact quadratic form of the computed ``y_r, y_b, S`` exceeds
    :math:`g(1 + 2^{-20})`.  The closed form :func:`d2_2x2` computes it with a
    relative error below :math:`(5\frac{1+\rho}{1-\rho} + 2\frac{1+\rho^2}{1-\rho^2} + 1)u`
    (:math:`u = 2^{-53}`, :math:`\rho` the correlation of S), which the condition
    on det S (:math:`1 - \rho^2 \ge 2^{-10}`) bounds by about :math:`2.7\times10^{-12}`,
    far inside the margin; so the computed d^2 is above the gate, and the
    measurement's decision (the lowest d^2 within the gate, or a new landmark)
    is the one :func:`d2` gives.  ``y_b`` lets the update of the chosen landmark
    skip its own ``atan2`` (:func:`ekf_step_given`).
    """
    dx = mx - px
    dy = my - py
    if dx * dx + dy * dy < _Q_MIN:  # on or next to the sensor: unobservable
        return np.inf, 0.0
    t = innovation_terms(px, py, z0, mx, my, s00, s01, s11, R00, R01, R11)
    return d2_given(th, z1, dx, dy, t[7], t[12], t[13], t[14], gate)


@_jit
def ekf_step(mx, my, s00, s01, s11, px, py, th, z0, z1, r00, r01, r11):
    """Copy of :func:`lmlib.ekf._update_floats` (the Joseph-form update of :func:`lmlib.ekf.ekf_update`).

    Returns ``(mu_x, mu_y, Sigma_00, Sigma_01, Sigma_11)``.
    """
    y1 = wrap(z1 - math.atan2(my - py, mx - px) + th)
    return ekf_step_given(mx, my, s00, s01, s11, px, py, z0, y1, r00, r01, r11)


@_jit
def ekf_step_given(mx, my, s00, s01, s11, px, py, z0, y1, r00, r01, r11):
    """:func:`ekf_step` with the bearing innovation ``y1`` already computed (by :func:`d2_within`).

    The same operations as :func:`lmlib.ekf._update_floats` after its ``atan2``
    (:func:`innovation_terms`, then :func:`ekf_finish`): the map loop passes the
    ``y_b`` and the terms of the chosen landmark's d^2, the same expressions on
    the same floats, so the update is the same bit for bit.
    """
    t = innovation_terms(px, py, z0, mx, my, s00, s01, s11, r00, r01, r11)
    return ekf_finish(mx, my, s00, s01, s11, y1, r00, r01, r11, *t)


@_jit
def ekf_finish(mx, my, s00, s01, s11, y1, r00, r01, r11,
               dx, dy, r, h00, h01, h10, h11, y0, p00, p01, p10, p11, S00, S01, S11):
    """The rest of :func:`lmlib.ekf._update_floats` from its S: gain, mean, Joseph form.

    ``dx`` .. ``S11`` are :func:`innovation_terms` of the landmark (``y0`` its
    ``y_r``, ``S01`` its ``S_rb``).  Returns ``(mu_x, mu_y, Sigma_00, Sigma_01, Sigma_11)``.
    """
    det = S00 * S11 - S01 * S01
    i00, i01, i11 = S11 / det, -S01 / det, S00 / det
    k00, k01 = p00 * i00 + p01 * i01, p00 * i01 + p01 * i11
    k10, k11 = p10 * i00 + p11 * i01, p10 * i01 + p11 * i11
    if S00 <= _WIDE_PRIOR * r00 and S11 <= _WIDE_PRIOR * r11:
        # A = I - K H
        a00, a01 = 1.0 - (k00 * h00 + k01 * h10), -(k00 * h01 + k01 * h11)
        a10, a11 = -(k10 * h00 + k11 * h10), 1.0 - (k10 * h01 + k11 * h11)
    else:
        # A prior far wider than R: I - K H cancels catastrophically (1.6e-10 relative
        # at 1e20 I, every digit at 1e30 I).  The same A as H^-1 R S^-1 H (equal,
        # since S - H Sigma H^T = R) has no difference.  H^-1 = [[dx/r, -dy], [dy/r, dx]].
        g00, g01 = i00 * h00 + i01 * h10, i00 * h01 + i01 * h11
        g10, g11 = i01 * h00 + i11 * h10, i01 * h01 + i11 * h11
        e00, e01 = r00 * g00 + r01 * g10, r00 * g01 + r01 * g11
        e10, e11 = r01 * g00 + r11 * g10, r01 * g01 + r11 * g11
        a00, a01 = dx / r * e00 - dy * e10, dx / r * e01 - dy * e11
        a10, a11 = dy / r * e00 + dx * e10, dy / r * e01 + dx * e11
    b00, b01 = a00 * s00 + a01 * s01, a00 * s01 + a01 * s11
    b10, b11 = a10 * s00 + a11 * s01, a10 * s01 + a11 * s11
    c00, c01 = k00 * r00 + k01 * r01, k00 * r01 + k01 * r11
    c10, c11 = k10 * r00 + k11 * r01, k10 * r01 + k11 * r11
    n00 = b00 * a00 + b01 * a01 + c00 * k00 + c01 * k01
    n11 = b10 * a10 + b11 * a11 + c10 * k10 + c11 * k11
    n01 = 0.5 * ((b00 * a10 + b01 * a11 + c00 * k10 + c01 * k11)
                 + (b10 * a00 + b11 * a01 + c10 * k00 + c11 * k01))
    return mx + k00 * y0 + k01 * y1, my + k10 * y0 + k11 * y1, n00, n01, n11


@_jit
def _cell(x, y, x0, y0, inv_c, nx, ny, offset):
    """The cell holding (x, y) in a grid of ``nx`` x ``ny`` cells of side ``1 / inv_c`` (clamped).

    A product by ``inv_c`` instead of a division by the side: any cell size keeps
    the index exact, as long as filing and querying use the same monotone map from
    coordinate to cell (both go through ``(x - x0) * inv_c``, and rounding keeps
    it monotone).
    """
    ix = math.floor((x - x0) * inv_c)
    iy = math.floor((y - y0) * inv_c)
    ix = min(max(ix, 0), nx - 1)
    iy = min(max(iy, 0), ny - 1)
    return offset + int(ix) * ny + int(iy)


@_jit
def _link(i, cell, head, nxt, prv, cell_of):
    j = head[cell]
    nxt[i] = j
    prv[i] = -1
    if j >= 0:
        prv[j] = i
    head[cell] = i
    cell_of[i] = cell


@_jit
def _unlink(i, head, nxt, prv, cell_of):
    a, b = prv[i], nxt[i]
    if a >= 0:
        nxt[a] = b
    else:
        head[cell_of[i]] = b
    if b >= 0:
        prv[b] = a


@_jit
def map_run(start, P, Z, pose_of, G, R00a, R01a, R11a, r_step, gate, sigma0_sq, lam_small,
            grid, head, n, lam_wide, L, counts, nxt, prv, cell_of, assoc, stats):
    """Run the mapper from measurement ``start`` until the end or until the storage is full.

    ``G`` (M, 4) holds every ``g(x, z)`` (:func:`inverse_all`) and both query radii
    (:func:`radii_all`; the wide one for ``grid[8]``, recomputed here once the
    running largest eigenvalue has grown past it): computed in passes of their own,
    whose iterations do not wait for one another, instead of at the head of each
    measurement's chain of dependent steps.  ``L`` (cap, 8) holds each
    landmark's ``mx, my, s00, s01, s11, lam`` in one row.

    ``R00a``, ``R01a``, ``R11a`` hold the entries of R (``R01a`` the mean of the two
    off-diagonal ones): one per measurement (``r_step`` = 1, a noise model) or
    one for all (``r_step`` = 0, a constant R).

    ``grid`` = (x0, y0, c_wide, nx_wide, ny_wide, c_narrow, nx_narrow, ny_narrow, lam_pre) as
    floats; ``head`` holds the first landmark of every cell of both grids (wide first).
    Returns ``(next measurement, number of landmarks, running largest eigenvalue)``;
    the caller grows the per-landmark arrays and calls again while measurements remain.
    ``stats[0]`` counts the d^2 evaluations, ``stats[1]`` the landmarks visited.
    """
    x0, y0 = grid[0], grid[1]
    cw, nxw, nyw = grid[2], int(grid[3]), int(grid[4])
    cn, nxn, nyn = grid[5], int(grid[6]), int(grid[7])
    off_n = nxw * nyw
    iw, i_n = 1.0 / cw, 1.0 / cn
    lam_pre = grid[8]
    cap = len(L)
    m_total = len(Z)
    # the counters live in registers, not in ``stats``, inside the loop
    n_d2, n_visited = 0, 0
    k = start
    while k < m_total:
        if n == cap:
            break
        p = pose_of[k]
        px, py, th = P[p, 0], P[p, 1], P[p, 2]
        z0, z1 = Z[k, 0], Z[k, 1]
        kr = k * r_step
        R00, R01, R11 = R00a[kr], R01a[kr], R11a[kr]
        cx, cy = G[k, 0], G[k, 1]
        best = -1
        best_d2 = np.inf
        best_yb = 0.0
        for tier in range(2):
            if tier == 0:
                rho = G[k, 2] if lam_wide == lam_pre else gate_radius(z0, lam_wide, gate,
                                                                      R00, R11)
                ic, nx, ny, off = iw, nxw, nyw, 0
            else:
                rho = G[k, 3]
                ic, nx, ny, off = i_n, nxn, nyn, off_n
            rho2 = rho * rho
            ix0 = int(min(max(math.floor((cx - rho - x0) * ic), 0), nx - 1))
            ix1 = int(min(max(math.floor((cx + rho - x0) * ic), 0), nx - 1))
            iy0 = int(min(max(math.floor((cy - rho - y0) * ic), 0), ny - 1))
            iy1 = int(min(max(math.floor((cy + rho - y0) * ic), 0), ny - 1))
            for ix in range(ix0, ix1 + 1):
                for iy in range(iy0, iy1 + 1):
                    i = head[off + ix * ny + iy]
                    while i >= 0:
                        n_visited += 1
                        mxi, myi = L[i, 0], L[i, 1]
                        ex, ey = mxi - cx, myi - cy
                        if ex * ex + ey * ey <= rho2:
                            n_d2 += 1
                            dx, dy = mxi - px, myi - py
                            if dx * dx + dy * dy >= _Q_MIN:  # else unobservable: d^2 = inf
                                t = innovation_terms(px, py, z0, mxi, myi, L[i, 2], L[i, 3],
                                                     L[i, 4], R00, R01, R11)
                                # the pre-test against the best d^2 so far when lower: a
                                # landmark whose d^2 must exceed it cannot be chosen
                                d, yb = d2_given(th, z1, dx, dy, t[7], t[12], t[13], t[14],
                                                 min(gate, best_d2))
                                # the lowest index among equal d^2, as argmin over the map
                                if d < best_d2 or (d == best_d2 and i < best):
                                    best, best_d2, best_yb = i, d, yb
                        i = nxt[i]
        if best >= 0 and best_d2 <= gate:
            i = best
            a, b, c_, d_, e_ = ekf_step_given(L[i, 0], L[i, 1], L[i, 2], L[i, 3], L[i, 4],
                                              px, py, z0, best_yb, R00, R01, R11)
            L[i, 0], L[i, 1], L[i, 2], L[i, 3], L[i, 4] = a, b, c_, d_, e_
            counts[i] += 1
            lam_i = max_eigenvalue_fast(c_, d_, e_)
            L[i, 5] = lam_i
            if lam_i > lam_wide:
                lam_wide = lam_i
        else:
            i = n
            n += 1
            L[i, 0], L[i, 1] = cx, cy
            L[i, 2], L[i, 3], L[i, 4] = sigma0_sq, 0.0, sigma0_sq
            counts[i] = 1
            L[i, 5] = sigma0_sq
            cell_of[i] = -1
        # (re)file landmark i in the grid its eigenvalue belongs to
        if L[i, 5] <= lam_small:
            cell = _cell(L[i, 0], L[i, 1], x0, y0, i_n, nxn, nyn, off_n)
        else:
            cell = _cell(L[i, 0], L[i, 1], x0, y0, iw, nxw, nyw, 0)
        if cell != cell_of[i]:
            if cell_of[i] >= 0:
                _unlink(i, head, nxt, prv, cell_of)
            _link(i, cell, head, nxt, prv, cell_of)
        assoc[k] = i
        k += 1
    stats[0] += n_d2
    stats[1] += n_visited
    return k, n, lam_wide


@_jit
def inverse_all(P, Z, pose_of, G):
    """Every ``g(x, z)`` into ``G`` (M, 2); returns their ``(x_min, y_min, x_max, y_max)``.

    The box is ``inf``, ``-inf`` when there is no measurement.  The ``g`` are
    :func:`inverse_model`'s, bit for bit, as :func:`map_run` needs them (a new
    landmark starts at its measurement's ``g``).
    """
    x_lo, y_lo, x_hi, y_hi = np.inf, np.inf, -np.inf, -np.inf
    for k in range(len(Z)):
        p = pose_of[k]
        x, y = inverse_model(P[p, 0], P[p, 1], P[p, 2], Z[k, 0], Z[k, 1])
        G[k, 0], G[k, 1] = x, y
        x_lo, x_hi = min(x_lo, x), max(x_hi, x)
        y_lo, y_hi = min(y_lo, y), max(y_hi, y)
    return x_lo, y_lo, x_hi, y_hi


@_jit
def radii_all(Z, R00a, R11a, r_step, lam_wide, lam_small, gate, G):
    """Both query radii of every measurement into ``G[:, 2]`` (for ``lam_wide``) and ``G[:, 3]``.

    :func:`gate_radius` of each measurement's range and R, as :func:`map_run`
    would compute them (the same call on the same floats).
    """
    if r_step == 0:  # one R: its terms of the radius are the same for all (hoisted)
        R_rr, R_bb = R00a[0], R11a[0]
        for k in range(len(Z)):
            G[k, 2] = gate_radius(Z[k, 0], lam_wide, gate, R_rr, R_bb)
            G[k, 3] = gate_radius(Z[k, 0], lam_small, gate, R_rr, R_bb)
        return
    for k in range(len(Z)):
        G[k, 2] = gate_radius(Z[k, 0], lam_wide, gate, R00a[k], R11a[k])
        G[k, 3] = gate_radius(Z[k, 0], lam_small, gate, R00a[k], R11a[k])


@_jit
def file_all(n, grid, head, lam_small, L, nxt, prv, cell_of):
    """File landmarks 0..n-1 of an initial map in the grid their eigenvalue belongs to."""
    x0, y0 = grid[0], grid[1]
    cw, nxw, nyw = grid[2], int(grid[3]), int(grid[4])
    cn, nxn, nyn = grid[5], int(grid[6]), int(grid[7])
    off_n = nxw * nyw
    iw, i_n = 1.0 / cw, 1.0 / cn
    for i in range(n):
        if L[i, 5] <= lam_small:
            cell = _cell(L[i, 0], L[i, 1], x0, y0, i_n, nxn, nyn, off_n)
        else:
            cell = _cell(L[i, 0], L[i, 1], x0, y0, iw, nxw, nyw, 0)
        _link(i, cell, head, nxt, prv, cell_of)
