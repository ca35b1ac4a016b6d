"""What each exercise's student may call from lmlib: the allow-list of the student view.

The sandboxed worker imports lmlib from a *student view* (:mod:`lmgrade.view`) that
holds only the names listed here for the exercise being graded, and what those names
need to run (their private helpers, by a closure over the source), minus anything
that computes a function the exercise asks for.  Nothing else of lmlib is in the
view: no other public function, no private kernel, no package data, no labs.

Each list is what the exercise's notebook and its worked solution import in their
graded cells (``from lmlib import ...``), and what honest variants of it use
(``tests/mutants/``: the lesson's loop over landmarks through ``ekf_update`` in ex06,
say): the functions written in *earlier* exercises that this one builds on, so that
a student need not paste them again.
A name missing here fails in the student's check with an ImportError that says the
view leaves it out; adding one needs the reason beside it.

An exercise without an entry (a new one, an instructor's own) gets an empty list:
nothing of lmlib.
"""

from __future__ import annotations

ALLOWED: dict = {
    # The measurement model itself: nothing to build on.
    "ex01": (),
    # The Jacobians are derived by hand and with sympy; h is not needed (a student who
    # differentiates numerically writes h in two lines).
    "ex02": (),
    # The EKF update: h, its Jacobian H and the bearing wrap of exercises 1 and 2.
    "ex03": ("wrap_angle", "range_bearing", "landmark_jacobian"),
    # d^2 and the gate: numpy and scipy.stats only.
    "ex04": (),
    # Initialisation: the inverse model g and its Jacobians G_x, G_z (exercises 1, 2), and
    # the lesson's sigma0 (a constant of the lesson's mapper).
    "ex05": ("inverse_range_bearing", "inverse_jacobians", "LESSON_SIGMA0"),
    # Association: h, H, the wrap and d^2 (exercises 1, 2, 4); or the innovation and S of
    # each landmark through the EKF update of exercise 3, and the inverse model.
    "ex06": ("wrap_angle", "range_bearing", "landmark_jacobian", "mahalanobis2", "ekf_update",
             "inverse_range_bearing"),
    # The mapper: association, the update, the inverse model, the wrap (a mapper that
    # associates by hand), and the map type it returns.
    "ex07": ("LandmarkMap", "inverse_range_bearing", "ekf_update", "associate", "wrap_angle"),
    # Map management: d^2 and the gate of exercise 4.
    "ex08": ("mahalanobis2", "chi2_gate"),
    # Poles from a scan: numpy only.
    "ex09": (),
    # Calibration and consistency: the measurement model h and the wrap of exercise 1 (the
    # residuals are z - h); lmlib.calibration, which computes every asked function, is not.
    "ex10": ("wrap_angle", "range_bearing"),
}


def allowed_for(exercise) -> tuple:
    """The public lmlib names the student of ``exercise`` may use (an Exercise or an id).

    Returns
    -------
    tuple of str
        Names of ``lmlib``'s top level (``lmlib.__all__``); empty for an exercise
        without an entry.
    """
    ex_id = exercise if isinstance(exercise, str) else getattr(exercise, "id", None)
    if not isinstance(ex_id, str):
        raise TypeError(f"exercise must be an Exercise or an exercise id, got {exercise!r}")
    return tuple(ALLOWED.get(ex_id, ()))
