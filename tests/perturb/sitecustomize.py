"""Make this Python compute as another CPU would: the suite's perturbation mode (``LMLIB_PERTURB=1``).

The last bits of numpy's transcendental functions (sin, cos, atan2, exp, ...) and of BLAS
products depend on the CPU: AVX-512, AVX2 and arm64 take different code paths. A test or a
stored notebook output that holds those bits passes on the machine that wrote it and fails
on the next one. This module lets one machine play "the next one":

(a) numpy's CPU dispatch is limited to its baseline (``NPY_DISABLE_CPU_FEATURES`` names every
    dispatched feature this CPU has) and OpenBLAS runs an older core's kernels
    (``OPENBLAS_CORETYPE``), so the code paths differ from an unperturbed run;
(b) numpy's transcendental ufuncs return their result moved by one ulp (up or down, chosen
    by the result's own last bit, so a run is deterministic), which is what another libm or
    SIMD width does to the last bit. Results that are whole numbers (``cos(0) == 1``) are
    exact on every CPU and are left alone. Correctly rounded operations (+, *, /, sqrt) are
    the same everywhere and are not touched; neither is ``math`` (numba compiles it).

Python imports this file at start-up as ``sitecustomize`` when its folder is on
``PYTHONPATH``; :func:`activate` (called by ``tests/conftest.py`` when ``LMLIB_PERTURB=1``)
sets that up once for the pytest process and everything it starts: xdist workers, nbval's
notebook kernels and the subprocesses of the tests. It is a test aid, never imported by lmlib.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ENV_FLAG = "LMLIB_PERTURB"

#: The ufuncs whose last bit differs between CPUs and libms (not the correctly rounded ones).
UFUNCS = ("sin", "cos", "tan", "arcsin", "arccos", "arctan", "arctan2", "hypot", "sinh", "cosh",
          "tanh", "exp", "exp2", "expm1", "log", "log2", "log10", "log1p", "cbrt")

_QUERY = ("from numpy._core._multiarray_umath import __cpu_dispatch__ as d, __cpu_features__ as f;"
          "print(' '.join(k for k in d if f.get(k)))")


def enabled() -> bool:
    """Is the perturbation mode asked for (``LMLIB_PERTURB`` set to anything but "" or "0")?"""
    return os.environ.get(ENV_FLAG, "") not in ("", "0")


def dispatched_features(python: str = sys.executable) -> str:
    """The CPU features numpy dispatches to on this machine, space-separated ("" if none).

    Asked of a fresh interpreter, since the variable must be set before numpy is imported.
    """
    try:
        out = subprocess.run([python, "-c", _QUERY], capture_output=True, text=True, timeout=60,
                             env={k: v for k, v in os.environ.items() if k != "NPY_DISABLE_CPU_FEATURES"})
    except (OSError, subprocess.TimeoutExpired):
        return ""
    return out.stdout.strip() if out.returncode == 0 else ""


def perturbed_environment(env: dict[str, str] | None = None) -> dict[str, str]:
    """``env`` (default: ``os.environ``) with the perturbation mode switched on, for a subprocess."""
    env = dict(os.environ if env is None else env)
    env[ENV_FLAG] = "1"
    if "NPY_DISABLE_CPU_FEATURES" not in env:
        env["NPY_DISABLE_CPU_FEATURES"] = dispatched_features()
    if "OPENBLAS_CORETYPE" not in env:
        # an older core's kernels: other blocking, other summation order in matrix products
        machine = platform.machine().lower()
        if machine in ("x86_64", "amd64"):
            env["OPENBLAS_CORETYPE"] = "Nehalem"
        elif machine in ("arm64", "aarch64"):
            env["OPENBLAS_CORETYPE"] = "ARMV8"
    paths = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    if str(HERE) not in paths:
        env["PYTHONPATH"] = os.pathsep.join([str(HERE), *paths])
    return env


def activate() -> None:
    """Switch this process and every process it starts to the perturbation mode."""
    os.environ.update(perturbed_environment())
    patch_numpy()


def _nudge(x, in_place: bool = False):
    import numpy as np

    if isinstance(x, np.ndarray) and x.dtype == np.float64:
        movable = np.isfinite(x) & (x != np.round(x))
        if not movable.any():
            return x
        up = (x.view(np.uint64) & np.uint64(1)).astype(bool)
        moved = np.where(movable, np.nextafter(x, np.where(up, np.inf, -np.inf)), x)
        if in_place:
            x[...] = moved
            return x
        return moved.reshape(x.shape) if x.ndim else moved[()]
    if isinstance(x, np.float64):
        return np.float64(_nudge(np.asarray(x)))
    return x


class PerturbedUfunc:
    """A numpy ufunc whose results come back one ulp off; every attribute is the ufunc's own.

    Not a function: numba registers its kernels by the ufuncs it finds on the numpy module
    and asks them for ``nin``, ``nout`` and ``types``, so those must keep answering.
    """

    def __init__(self, ufunc):
        self.ufunc = ufunc
        self.__name__ = self.__qualname__ = ufunc.__name__
        self.__doc__ = ufunc.__doc__

    def __call__(self, *args, **kwargs):
        result = self.ufunc(*args, **kwargs)
        return _nudge(result, in_place=kwargs.get("out") is not None)

    def __getattr__(self, name):
        return getattr(self.ufunc, name)

    def __repr__(self) -> str:
        return f"<perturbed ufunc {self.ufunc.__name__!r}>"


def patch_numpy() -> None:
    """Replace numpy's transcendental ufuncs by versions off by one ulp (idempotent)."""
    import numpy as np

    for name in UFUNCS:
        f = getattr(np, name)
        if isinstance(f, np.ufunc):
            setattr(np, name, PerturbedUfunc(f))


if __name__ == "sitecustomize" and enabled():
    # Started as a child of a perturbed run: numpy is imported here, after the environment
    # (set by the parent) has limited its dispatch.
    patch_numpy()
