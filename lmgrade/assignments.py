"""Assignments: named sets of exercises with a due date and a late policy.

An assignments file (``assignments.toml`` at the repository root, or ``--assignments
FILE``) holds one table per assignment::

    [week3]
    exercises = ["ex03", "ex04"]
    due = 2027-02-12T23:59:00+01:00     # ISO 8601 with a zone (a TOML datetime or a string)
    penalty_per_day = 10                 # percent of the score per day late, started days count
    max_penalty = 50                     # percent, the cap (default 100)
    cutoff = 2027-02-19T23:59:00+01:00   # optional: submitted after it, the score is zero

``grade --assignment week3`` grades only those exercises (the maximum is theirs, the
feedback names no other exercise) and applies the policy: a submission's time is the
one the collect step read from the LMS when given, else the newest modification time
of the notebooks graded (of all its files when none is), and the row says which.
With ``d`` days late (``ceil((submitted - due) / 24 h)``, 0 when on time) the penalty is
``min(penalty_per_day * d, max_penalty)`` percent, or 100 % after ``cutoff``; the score
is ``score_before_penalty * (1 - penalty / 100)``.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Iterable, Mapping
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_FILE = ROOT / "assignments.toml"
_EXERCISE_ID = re.compile(r"^ex\d\d$")
_KEYS = {"exercises", "due", "penalty_per_day", "max_penalty", "cutoff", "title"}
DAY = timedelta(days=1)


class LatePolicy(NamedTuple):
    """Percent of the score lost per (started) day late, the cap, and the zero cut-off."""

    penalty_per_day: float = 0.0
    max_penalty: float = 100.0
    cutoff: datetime | None = None


class Assignment(NamedTuple):
    name: str
    exercises: tuple
    due: datetime
    policy: LatePolicy
    title: str = ""


class SubmissionTime(NamedTuple):
    """When a submission was handed in, and where that was read (``"lms"``,
    ``"file mtime"``)."""

    when: datetime
    source: str


class Lateness(NamedTuple):
    """The policy applied to one submission: ``penalty`` in percent."""

    submitted: datetime
    source: str
    due: datetime
    late_days: int
    penalty: float
    after_cutoff: bool


class AssignmentError(ValueError):
    """The assignments file or the assignment asked for is wrong; the message says how."""


# --- the file -----------------------------------------------------------------------------

def _datetime(value, what: str) -> datetime:
    if isinstance(value, str):
        try:
            value = datetime.fromisoformat(value)
        except ValueError:
            raise AssignmentError(f"{what} must be an ISO 8601 date and time with a zone "
                                  f"(2027-02-12T23:59:00+01:00), got {value!r}") from None
    if not isinstance(value, datetime):         # a TOML date alone is a date, not a datetime
        raise AssignmentError(f"{what} must be a date and time with a zone "
                              f"(2027-02-12T23:59:00+01:00), got {value!r}")
    if value.tzinfo is None or value.utcoffset() is None:
        raise AssignmentError(f"{what} has no time zone: write it with one, as in "
                              f"{value.isoformat()}+01:00 or {value.isoformat()}Z")
    return value


def _percent(value, what: str, default: float) -> float:
    if value is None:
        return default
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
            0 <= value <= 100):
        raise AssignmentError(f"{what} must be a percentage from 0 to 100, got {value!r}")
    return float(value)


def parse_assignment(name: str, table, known: Iterable[str] | None = None) -> Assignment:
    """One ``[name]`` table of the file as an :class:`Assignment` (``known``: the valid
    exercise ids)."""
    where = f"assignment {name!r}"
    if not isinstance(table, dict):
        raise AssignmentError(f"{where} must be a table ([{name}] with exercises and due)")
    unknown = sorted(set(table) - _KEYS)
    if unknown:
        raise AssignmentError(f"{where}: unknown key(s) {', '.join(unknown)} "
                              f"(expected {', '.join(sorted(_KEYS))})")
    ids = table.get("exercises")
    if (not isinstance(ids, list) or not ids
            or not all(isinstance(e, str) and _EXERCISE_ID.match(e) for e in ids)):
        raise AssignmentError(f"{where}: exercises must be a non-empty list of exercise ids "
                              f"such as [\"ex03\", \"ex04\"], got {ids!r}")
    if len(set(ids)) != len(ids):
        raise AssignmentError(f"{where}: exercises lists an id twice: {ids!r}")
    if known is not None:
        missing = sorted(set(ids) - set(known))
        if missing:
            raise AssignmentError(f"{where}: no such exercise {', '.join(missing)} "
                                  f"(the exercises are {', '.join(sorted(known))})")
    if "due" not in table:
        raise AssignmentError(f"{where} has no due date (due = 2027-02-12T23:59:00+01:00)")
    due = _datetime(table["due"], f"{where}: due")
    cutoff = table.get("cutoff")
    cutoff = None if cutoff is None else _datetime(cutoff, f"{where}: cutoff")
    if cutoff is not None and cutoff < due:
        raise AssignmentError(f"{where}: cutoff ({cutoff.isoformat()}) is before the due "
                              f"date ({due.isoformat()})")
    policy = LatePolicy(_percent(table.get("penalty_per_day"), f"{where}: penalty_per_day", 0.0),
                        _percent(table.get("max_penalty"), f"{where}: max_penalty", 100.0),
                        cutoff)
    title = table.get("title", "")
    if not isinstance(title, str):
        raise AssignmentError(f"{where}: title must be text, got {title!r}")
    return Assignment(name, tuple(sorted(ids)), due, policy, title)


def load_assignments(path=None, known: Iterable[str] | None = None) -> dict:
    """``{name: Assignment}`` from the TOML file ``path`` (default: the repository's
    ``assignments.toml``)."""
    path = Path(path) if path is not None else DEFAULT_FILE
    try:
        import tomllib  # Python 3.11+
    except ModuleNotFoundError:                 # 3.10: the same parser, as a package
        try:
            import tomli as tomllib
        except ModuleNotFoundError:
            raise AssignmentError("reading assignments.toml on Python 3.10 needs the package "
                                  "tomli (pip install tomli)") from None
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise AssignmentError(f"no assignments file at {path} (write one, see "
                              "assignments.toml in the repository, or pass --assignments FILE)"
                              ) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise AssignmentError(f"cannot read the assignments file {path}: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise AssignmentError(f"{path} is not valid TOML: {exc}") from None
    known = None if known is None else sorted(known)
    return {name: parse_assignment(name, table, known) for name, table in data.items()}


def find_assignment(name: str, path=None, known: Iterable[str] | None = None) -> Assignment:
    """The assignment called ``name`` in the file ``path`` (see :func:`load_assignments`)."""
    if not isinstance(name, str) or not name:
        raise TypeError(f"assignment must be a name such as 'week3', got {name!r}")
    table = load_assignments(path, known)
    if name not in table:
        listed = ", ".join(sorted(table)) or "none"
        raise AssignmentError(f"no assignment {name!r} in {path or DEFAULT_FILE} "
                              f"(it defines: {listed})")
    return table[name]


# --- lateness -----------------------------------------------------------------------------

def submission_time(files: Iterable, lms: datetime | None = None) -> SubmissionTime | None:
    """The LMS's time when given, else the newest modification time of ``files``
    (UTC); None when neither is known."""
    if lms is not None:
        return SubmissionTime(_datetime(lms, "the LMS submission time"), "lms")
    newest = None
    for f in files:
        try:
            stamp = os.lstat(f).st_mtime
        except OSError:
            continue
        newest = stamp if newest is None else max(newest, stamp)
    if newest is None:
        return None
    return SubmissionTime(datetime.fromtimestamp(newest, tz=timezone.utc), "file mtime")


def lateness(assignment: Assignment, time: SubmissionTime) -> Lateness:
    """The policy of ``assignment`` applied to a submission handed in at ``time``."""
    when = time.when.astimezone(assignment.due.tzinfo)
    late = when - assignment.due
    days = math.ceil(late / DAY) if late > timedelta(0) else 0
    policy = assignment.policy
    after_cutoff = policy.cutoff is not None and when > policy.cutoff
    penalty = 100.0 if after_cutoff else min(policy.penalty_per_day * days, policy.max_penalty)
    return Lateness(when, time.source, assignment.due, days, float(penalty), after_cutoff)


def penalised(score: float, late: Lateness | None) -> float:
    """``score`` after the late penalty (unchanged when ``late`` is None)."""
    if late is None:
        return float(score)
    return float(score) * (1.0 - late.penalty / 100.0)


def submission_files(path, notebooks: Mapping) -> list:
    """The files whose times date a submission: the notebooks graded, else all of its
    files (a folder) or the file itself."""
    if notebooks:
        return sorted(Path(p) for p in notebooks.values())
    path = Path(path)
    if path.is_dir():
        return sorted(p for p in path.rglob("*")
                      if ".ipynb_checkpoints" not in p.parts and p.is_file())
    return [path]


# --- what the row and the feedback show ---------------------------------------------------------

ROW_COLUMNS = ("submitted_at", "submitted_from", "late_days", "penalty", "score_before_penalty")


def row_fields(late: Lateness | None, score_before: str) -> list:
    """The gradebook cells of :data:`ROW_COLUMNS` (empty when the time is unknown)."""
    if late is None:
        return ["", "unknown", "", "", score_before]
    return [late.submitted.isoformat(timespec="seconds"), late.source, str(late.late_days),
            f"{late.penalty:g}%", score_before]


def feedback_lines(late: Lateness | None, score_before: str, score_after: str) -> list:
    """The lines of the student's feedback about lateness."""
    if late is None:
        return ["Submitted: time unknown, no late penalty applied."]
    lines = [f"Due: {late.due.isoformat()}; submitted: "
             f"{late.submitted.isoformat(timespec='seconds')} "
             f"(from the {'LMS' if late.source.startswith('lms') else 'file modification time'})."]
    if late.after_cutoff:
        lines.append(f"Submitted after the cut-off: penalty 100%, score {score_before} -> "
                     f"{score_after}.")
    elif late.late_days:
        lines.append(f"Late by {late.late_days} day{'s' if late.late_days != 1 else ''}: "
                     f"penalty {late.penalty:g}%, score {score_before} -> {score_after}.")
    else:
        lines.append("On time: no penalty.")
    return lines
