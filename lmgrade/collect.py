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
who it is (an LMS id, an email, a name) for :func:`lmgrade.roster.match`.  Notebooks are
matched to exercises later, by the exercise id anywhere in their file names.
"""

from __future__ import annotations

import re
import unicodedata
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
                             lms_id=who.get("sid", ""), email=who.get("email", "")))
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
