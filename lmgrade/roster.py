"""The class roster: who the students are, as the LMS knows them.

A roster is a CSV file as Canvas or Moodle export it (or any CSV with an id, a name and
an email column): :func:`read_roster` accepts the usual header spellings (Canvas's
``Student, ID, SIS User ID, SIS Login ID, Section``; Moodle's ``First name, Surname, ID
number, Username, Email address``; plain ``id, name, email``).  :func:`match` finds the
roster entry of one submission from what the download tells (an LMS user id, an email,
a name); :func:`assign` does it for a batch and reports, never guesses: a submission
that matches no entry or several, and a student with several submissions, get an issue
each, and none of them is given a student.
"""

from __future__ import annotations

import csv
import io
import unicodedata
from pathlib import Path
from typing import NamedTuple


class Student(NamedTuple):
    """One roster entry (empty strings for what the roster does not give)."""

    id: str             # the LMS id (Canvas's ID, Moodle's ID number, or the roster's id)
    name: str           # as the roster spells it ("Smith, John" in Canvas)
    email: str = ""
    sis_id: str = ""    # Canvas's SIS User ID
    login: str = ""     # Canvas's SIS Login ID, Moodle's Username
    section: str = ""
    first: str = ""
    last: str = ""


#: Header spellings (compared after :func:`_header`) -> Student field.
HEADERS = {
    "id": "id", "student id": "id", "user id": "id", "userid": "id", "canvas id": "id",
    "id number": "id", "idnumber": "id", "student number": "id", "identifier": "id",
    "sid": "id", "student": "name", "name": "name", "student name": "name",
    "full name": "name", "fullname": "name", "email": "email", "email address": "email",
    "e-mail": "email", "e-mail address": "email", "mail": "email",
    "sis user id": "sis_id", "sis id": "sis_id", "sis login id": "login",
    "login id": "login", "login": "login", "username": "login", "user name": "login",
    "section": "section", "sections": "section", "group": "section", "groups": "section",
    "first name": "first", "firstname": "first", "given name": "first",
    "last name": "last", "lastname": "last", "surname": "last", "family name": "last",
}


def _header(text: str) -> str:
    return " ".join(str(text).replace("_", " ").strip().lower().split())


def _columns(header: list, where: str) -> dict:
    """Student field -> column index (the first column of each spelling wins)."""
    cols = {}
    for k, h in enumerate(header):
        field = HEADERS.get(_header(h))
        if field and field not in cols:
            cols[field] = k
    if "id" not in cols:
        raise ValueError(f"roster {where}: no id column (expected one of ID, Student ID, "
                         f"ID number, SID, id); its header is {header}")
    if "name" not in cols and not ("first" in cols and "last" in cols):
        raise ValueError(f"roster {where}: no name column (expected Student, Name, Full name, "
                         f"or First name and Surname); its header is {header}")
    return cols


def parse_roster(text: str, where: str = "<text>") -> tuple:
    """The students of a roster CSV's ``text``, in file order (see :func:`read_roster`)."""
    rows = [r for r in csv.reader(io.StringIO(text.lstrip("\ufeff"))) if any(c.strip() for c in r)]
    if not rows:
        raise ValueError(f"roster {where}: the file is empty")
    cols = _columns(rows[0], where)
    students, seen = [], {}
    for line, row in enumerate(rows[1:], start=2):
        def get(field, row=row):
            k = cols.get(field)
            return unicodedata.normalize("NFC", row[k].strip()) if k is not None and k < len(row) else ""

        first, last = get("first"), get("last")
        name = get("name") or " ".join(p for p in (first, last) if p)
        sid = get("id")
        # Canvas's export has a "Points Possible" row (and sometimes "Test Student").
        if not sid or "points possible" in name.lower():
            continue
        if sid in seen:
            raise ValueError(f"roster {where}: id {sid!r} appears twice (lines {seen[sid]} and "
                             f"{line})")
        seen[sid] = line
        students.append(Student(sid, name, get("email"), get("sis_id"), get("login"),
                                get("section"), first, last))
    return tuple(students)


def read_roster(path) -> tuple:
    """The students of the roster CSV at ``path`` (UTF-8, a BOM allowed), in file order.

    Raises
    ------
    ValueError
        The file has no id or name column, or an id appears twice.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"roster must be a readable UTF-8 CSV file, got {str(path)!r}: {exc}"
                         ) from None
    return parse_roster(text, str(path))


def name_key(text: str) -> str:
    """Letters and digits of ``text``, NFC, case-folded: ``"Smith, John"`` -> ``"smithjohn"``."""
    text = unicodedata.normalize("NFC", str(text)).casefold()
    return "".join(ch for ch in text if unicodedata.category(ch)[0] in "LN")


def _name_parts(s: Student) -> tuple:
    if s.first or s.last:
        return s.first, s.last
    if "," in s.name:                        # Canvas's sortable name, "Last, First"
        last, first = s.name.split(",", 1)
        return first.strip(), last.strip()
    words = s.name.split()
    return " ".join(words[:-1]), (words[-1] if words else "")


def name_keys(s: Student) -> set:
    """Every spelling a download may use for ``s``: ``johnsmith``, ``smithjohn``, login."""
    first, last = _name_parts(s)
    keys = {name_key(s.name), name_key(first + last), name_key(last + first),
            name_key(s.login), name_key(s.email.split("@")[0])}
    return {k for k in keys if k}


class Match(NamedTuple):
    """The roster entry of one submission, or why there is none."""

    student: Student | None
    issue: str = ""                  # "" when matched
    claimed: Student | None = None   # a duplicate's student (not given to any row)


def match(roster, *, lms_id: str = "", email: str = "", name: str = "") -> Match:
    """The one roster entry that an LMS id, else an email, else a name identifies.

    The first of these the download gives decides (an id is never overridden by a
    name).  Several entries for the same key is an issue, never a guess.
    """
    tiers = []
    if lms_id:
        tiers.append(("id", [s for s in roster if lms_id in (s.id, s.sis_id)]))
    if email:
        tiers.append(("email", [s for s in roster if s.email and
                                s.email.casefold() == email.casefold()]))
    if name:
        key = name_key(name)
        tiers.append(("name", [s for s in roster if key and key in name_keys(s)]))
    for how, found in tiers:
        if len(found) == 1:
            return Match(found[0])
        if len(found) > 1:
            who = ", ".join(f"{s.name} ({s.id})" for s in found)
            return Match(None, f"its {how} matches several students in the roster: {who}")
    given = ", ".join(f"{k} {v!r}" for k, v in (("id", lms_id), ("email", email),
                                                 ("name", name)) if v)
    return Match(None, f"not in the roster (looked for {given})")


def assign(keys, roster) -> list:
    """A :class:`Match` per submission; a student claimed by several submissions is an
    issue on each of them (none is chosen).

    ``keys``: per submission, a dict with any of ``lms_id``, ``email``, ``name``.
    """
    matches = [match(roster, **k) for k in keys]
    claims: dict = {}
    for k, m in enumerate(matches):
        if m.student is not None:
            claims.setdefault(m.student.id, []).append(k)
    for ks in claims.values():
        if len(ks) > 1:
            student = matches[ks[0]].student
            for k in ks:
                matches[k] = Match(None, f"duplicate: {len(ks)} submissions match "
                                         f"{student.name} ({student.id})", student)
    return matches


def without_submission(matches, roster) -> list:
    """The roster's students that no submission matched (duplicates count as matched)."""
    claimed = {(m.student or m.claimed).id for m in matches if (m.student or m.claimed)}
    return [s for s in roster if s.id not in claimed]
