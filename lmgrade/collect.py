"""Bulk downloads from an LMS, read as one submission per student.

:func:`detect_layout` recognises the folder an LMS's "download all submissions" gives:

``canvas``
    one flat folder of files named ``<name>[_LATE]_<user id>_<submission id>_<file>``
    (``smithjohn_12345_678901_ex03_ekf_update.ipynb``); a student's files share the user id.
``moodle``
    a folder per student, ``<Full Name>_<participant id>_assignsubmission_file_/`` (or the
    same prefix on each file when Moodle's "download in folders" is off).
``gradescope``
    Gradescope's "Export Submissions": ``submission_metadata.yml`` beside one
    ``submission_<id>/`` folder per submission; the metadata names the submitters.
``plain``
    a folder holding one folder per student (only when asked: ``--layout plain``, since a
    student's own folder may hold subfolders too).

:func:`collect` returns a :class:`Collected` per student, with what the layout tells about
who it is (an LMS id, an email, a name) for :func:`lmgrade.roster.match`, and what it tells
about when: Gradescope's metadata has each submission's ``:created_at:`` (its time), Canvas's
file names say ``_LATE`` (late or not, no time).  Notebooks are matched to exercises later,
by the exercise id anywhere in their file names.

Other submission times come from a CSV (``grade --submitted-at FILE``, read by
:func:`read_submission_times`): a column ``submission`` (a submission's path, as given or as
``collect`` lists it, or the student's LMS id, roster id or email) and a column
``submitted_at`` (ISO 8601 with a zone); ``collect --times FILE`` writes one to fill in.
"""

from __future__ import annotations

import csv
import re
import unicodedata
from datetime import datetime
from pathlib import Path
from typing import NamedTuple

LAYOUTS = ("canvas", "moodle", "gradescope", "plain")
CANVAS_FILE = re.compile(r"^(?P<name>[^_]+?)(?P<late>_LATE)?_(?P<uid>\d+)_(?P<sub>\d+)_(?P<file>.+)$")
MOODLE_NAME = re.compile(r"^(?P<name>.+?)_(?P<pid>\d+)_assignsubmission_[a-z]+(?:_(?P<file>.*))?$")
GRADESCOPE_METADATA = "submission_metadata.yml"


class Collected(NamedTuple):
    """One student's submission in a download."""

    name: str            # the student's name as the download spells it
    path: str            # the student's folder, or (Canvas) the download folder
    files: tuple         # the submission's notebooks (str paths, sorted)
    layout: str          # one of LAYOUTS
    lms_id: str = ""     # the LMS user id (Canvas), else ""
    email: str = ""      # (Gradescope)
    late: bool = False   # the LMS marked it late (Canvas's _LATE)
    feedback_as: str = ""  # where the student's feedback goes in the LMS's bulk upload
    submitted_at: datetime | None = None   # the LMS's submission time (Gradescope), if given
    time_note: str = ""  # why the LMS's time could not be used, if it could not


def _notebooks(folder: Path) -> list:
    return sorted(p for p in folder.rglob("*.ipynb")
                  if ".ipynb_checkpoints" not in p.parts and not p.name.startswith("._"))


def detect_layout(folder) -> str | None:
    """``"canvas"``, ``"moodle"`` or ``"gradescope"`` for a download folder, else None."""
    folder = Path(folder)
    if not folder.is_dir():
        return None
    if (folder / GRADESCOPE_METADATA).is_file():
        return "gradescope"
    entries = [p for p in folder.iterdir() if not p.name.startswith(".")]
    if not entries:
        return None
    if all(MOODLE_NAME.match(p.name) for p in entries):
        return "moodle"
    top = [p for p in entries if p.suffix == ".ipynb"]
    if top and all(CANVAS_FILE.match(p.name) for p in top) and all(
            p.is_file() or p.is_symlink() for p in entries):
        return "canvas"
    return None


def _nfc(text: str) -> str:
    return unicodedata.normalize("NFC", text)


def _canvas(folder: Path) -> list:
    by_user: dict = {}
    for p in sorted(folder.iterdir()):
        m = CANVAS_FILE.match(p.name)
        if m is None or p.suffix != ".ipynb":
            continue
        entry = by_user.setdefault(m["uid"], {"name": m["name"], "files": [], "late": False,
                                              "prefix": p.name[:m.start("file")]})
        entry["files"].append(str(p))
        entry["late"] |= bool(m["late"])
    # Canvas's "Re-Upload Submissions" attaches each file to the submission its name's
    # prefix (name, user id, submission id) names.
    return [Collected(_nfc(e["name"]), str(folder), tuple(sorted(e["files"])), "canvas",
                      lms_id=uid, late=e["late"], feedback_as=e["prefix"] + "feedback.html")
            for uid, e in sorted(by_user.items())]


def _moodle(folder: Path) -> list:
    by_student: dict = {}
    for p in sorted(folder.iterdir()):
        m = MOODLE_NAME.match(p.name)
        if m is None:
            continue
        entry = by_student.setdefault((m["name"], m["pid"]), {"paths": [], "files": []})
        entry["paths"].append(str(p))
        if p.is_dir():
            entry["files"] += [str(f) for f in _notebooks(p)]
        elif p.suffix == ".ipynb":
            entry["files"].append(str(p))
    # The participant id is Moodle's per-assignment number, not the user's id: the roster
    # is matched by name.
    # Moodle's "Upload multiple feedback files in a zip" wants the download's folder names.
    return [Collected(_nfc(name), " | ".join(sorted(e["paths"])), tuple(sorted(e["files"])),
                      "moodle", feedback_as=f"{name}_{pid}_assignsubmission_file_/feedback.html")
            for (name, pid), e in sorted(by_student.items())]


def _gradescope_metadata(path: Path) -> dict:
    """``{"submission_123": {"name": ..., "email": ..., "sid": ...}}`` (the first submitter)."""
    text = path.read_text(encoding="utf-8")
    try:
        import yaml

        data = yaml.safe_load(text) or {}
    except ImportError:                          # pragma: no cover - PyYAML is everywhere
        data = {}
    out = {}
    for key, value in (data.items() if isinstance(data, dict) else ()):
        subs = value.get(":submitters") if isinstance(value, dict) else None
        if isinstance(subs, list) and subs and isinstance(subs[0], dict):
            first = subs[0]
            out[str(key)] = {k: str(first.get(f":{k}") or "") for k in ("name", "email", "sid")}
            # A time the metadata spoils (no zone, a date alone) does not stop the
            # collection: the submission is dated by its files, and the row says why.
            created, out[str(key)]["created_at"] = value.get(":created_at"), None
            try:
                if created is not None:
                    out[str(key)]["created_at"] = parse_time(
                        created, f"{path.name}: {key}: :created_at:")
            except ValueError as exc:
                out[str(key)]["time_note"] = f"{exc}: its files' times were used"
    return out


def _gradescope(folder: Path) -> list:
    meta = _gradescope_metadata(folder / GRADESCOPE_METADATA)
    out = []
    for p in sorted(folder.iterdir()):
        if not p.is_dir() or p.name.startswith("."):
            continue
        who = meta.get(p.name, {})
        out.append(Collected(_nfc(who.get("name") or p.name), str(p),
                             tuple(str(f) for f in _notebooks(p)), "gradescope",
                             lms_id=who.get("sid", ""), email=who.get("email", ""),
                             submitted_at=who.get("created_at"),
                             time_note=who.get("time_note", "")))
    return out


def _plain(folder: Path) -> list:
    return [Collected(_nfc(p.name), str(p), tuple(str(f) for f in _notebooks(p)), "plain")
            for p in sorted(folder.iterdir()) if p.is_dir() and not p.name.startswith(".")]


def collect(folder, layout: str = "auto") -> list:
    """The submissions of the download ``folder``, one :class:`Collected` per student.

    Parameters
    ----------
    folder : str or Path
    layout : {"auto", "canvas", "moodle", "gradescope", "plain"}
        ``"auto"``: :func:`detect_layout` (a plain folder per student is never guessed).

    Raises
    ------
    ValueError
        ``folder`` is not a folder, ``layout`` is unknown, or ``"auto"`` recognises none.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"folder must be a download folder, got {str(folder)!r}")
    if layout not in ("auto", *LAYOUTS):
        raise ValueError(f"layout must be auto or one of {', '.join(LAYOUTS)}, got {layout!r}")
    if layout == "auto":
        layout = detect_layout(folder)
        if layout is None:
            raise ValueError(f"{folder} is not a Canvas, Moodle or Gradescope download "
                             "(pass layout 'plain' for a folder holding a folder per student)")
    return {"canvas": _canvas, "moodle": _moodle, "gradescope": _gradescope,
            "plain": _plain}[layout](folder)


# --- submission times ------------------------------------------------------------------------

#: Gradescope's metadata writes ``2027-02-12 22:10:03.123456000 -08:00`` (a space before the
#: offset, nanoseconds), which YAML reads as a datetime; as text it is parsed here.
_LMS_TIME = re.compile(r"^(?P<date>\d{4}-\d\d-\d\d)[T ](?P<time>\d\d:\d\d(?::\d\d)?)"
                       r"(?P<frac>\.\d+)?\s*(?P<zone>Z|[+-]\d\d(?::?\d\d)?)?$")


def parse_time(value, what: str) -> datetime:
    """``value`` (a datetime, or ISO 8601 text) as a datetime with a time zone.

    Raises
    ------
    ValueError
        ``value`` is not a date and time, or has no zone; the message starts with ``what``.
    """
    if isinstance(value, datetime):
        when = value
    else:
        m = _LMS_TIME.match(str(value).strip())
        if m is None:
            raise ValueError(f"{what}: expected an ISO 8601 date and time with a zone "
                             f"(2027-02-12T23:59:00+01:00), got {value!r}")
        zone = m["zone"] or ""
        zone = "+00:00" if zone == "Z" else zone
        frac = (m["frac"] or "")[:7]                  # microseconds: Python's resolution
        try:
            when = datetime.fromisoformat(f"{m['date']}T{m['time']}{frac}{zone}")
        except ValueError:
            raise ValueError(f"{what}: no such date or time: {value!r}") from None
    if when.tzinfo is None or when.utcoffset() is None:
        raise ValueError(f"{what}: the time {value!s} has no time zone: write it with one, "
                         "as in 2027-02-12T23:59:00+01:00 or 2027-02-12T22:59:00Z")
    return when


class TimeEntry(NamedTuple):
    """One row of a submission-times CSV."""

    key: str                 # a submission's path, or a student's LMS id, roster id or email
    when: datetime | None    # None: the row leaves the time blank (not known)
    line: int                # its line in the file, for messages


TIME_KEY, TIME_VALUE = "submission", "submitted_at"


def read_submission_times(path) -> list:
    """The rows of the submission-times CSV ``path`` (columns ``submission`` and
    ``submitted_at``; others are ignored), as :class:`TimeEntry`.

    Raises
    ------
    ValueError
        The file cannot be read, lacks a column, gives a submission twice, or a time is not
        ISO 8601 with a zone; the message names the file, the line and the value.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"submitted_at must be a readable CSV file of submission times, "
                         f"got {str(path)!r}: {exc}") from None
    reader = csv.DictReader(text.splitlines())
    header = [h.strip().lower() for h in (reader.fieldnames or [])]
    missing = [c for c in (TIME_KEY, TIME_VALUE) if c not in header]
    if missing:
        raise ValueError(f"{path}: the header must have the columns {TIME_KEY} and "
                         f"{TIME_VALUE}, got {', '.join(reader.fieldnames or []) or 'none'}")
    reader.fieldnames = header
    out, seen = [], {}
    for line, row in enumerate(reader, start=2):
        key = (row.get(TIME_KEY) or "").strip()
        value = (row.get(TIME_VALUE) or "").strip()
        if not key and not value:
            continue
        if not key:
            raise ValueError(f"{path} line {line}: no {TIME_KEY} for the time {value!r}")
        if key in seen:
            raise ValueError(f"{path} line {line}: {key!r} is given twice (line {seen[key]})")
        seen[key] = line
        when = parse_time(value, f"{path} line {line} ({key})") if value else None
        out.append(TimeEntry(key, when, line))
    return out


def times_csv(found) -> str:
    """A submission-times CSV for the :class:`Collected` ``found``: one row per submission,
    its time where the LMS's download gave one, blank where it did not (to fill in)."""
    import io

    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow([TIME_KEY, TIME_VALUE, "name", "lms_late"])
    for c in found:
        key = c.lms_id or (c.files[0] if c.layout == "canvas" and c.files else c.path)
        when = "" if c.submitted_at is None else c.submitted_at.isoformat()
        writer.writerow([key, when, c.name, "yes" if c.late else ""])
    return buf.getvalue()
