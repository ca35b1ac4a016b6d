"""Shared test settings: a headless matplotlib backend, a seeded generator, and the
perturbation mode that makes this machine compute as another CPU would.

``LMLIB_PERTURB=1 pytest ...`` runs the tests, and the notebooks under nbval, with numpy's
CPU dispatch limited and its transcendental functions off by one ulp (tests/perturb/
sitecustomize.py says how). A test that compares floats bit for bit across machines, or a
stored output that prints a digit the CPU decides, fails in that mode; the suite must not.
"""

import importlib.util
import os
from pathlib import Path

_PERTURB = Path(__file__).resolve().parent / "perturb" / "sitecustomize.py"


def _load_perturb():
    spec = importlib.util.spec_from_file_location("lmlib_test_perturb", _PERTURB)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


perturb = _load_perturb()
if perturb.enabled():
    # before numpy is imported here, so that its dispatch is limited in this process too
    perturb.activate()

import matplotlib  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

matplotlib.use("Agg")


def pytest_report_header(config):
    if perturb.enabled():
        env = os.environ
        return (f"perturbation mode: NPY_DISABLE_CPU_FEATURES={env.get('NPY_DISABLE_CPU_FEATURES')!r}, "
                f"OPENBLAS_CORETYPE={env.get('OPENBLAS_CORETYPE')!r}, "
                "numpy's transcendental ufuncs off by one ulp")
    return None


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)
