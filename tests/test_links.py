"""nbgitpuller links (lmgrade.links): the syntax nbgitpuller reads, every value url-encoded,
one link per exercise, and the lecturer's guide lists exactly what the command prints."""

from __future__ import annotations

import re
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

import pytest

from lmgrade import links as L

ROOT = Path(__file__).resolve().parents[1]
HUB = "https://hub.example.edu"
# A made-up repository: the course's own is named only in _config.yml (test_workflows).
REPO = "https://github.com/course-org/maps-course"


def test_a_link_is_nbgitpullers_syntax_written_out_by_hand():
    # Written out by hand from nbgitpuller's documented form: ':' is %3A, '/' is %2F.
    expected = ("https://hub.example.edu/hub/user-redirect/git-pull"
                "?repo=https%3A%2F%2Fgithub.com%2Fcourse-org%2Fmaps-course"
                "&urlpath=lab%2Ftree%2Fmaps-course%2Fexercises%2Fex03_ekf_update.ipynb"
                "&branch=main")
    assert L.nbgitpuller_link(HUB + "/", REPO, "main", "exercises/ex03_ekf_update.ipynb") \
        == expected
    classic = L.nbgitpuller_link(HUB, REPO, "main", "exercises/ex03_ekf_update.ipynb",
                                 interface="notebook")
    assert "&urlpath=tree%2Fmaps-course%2Fexercises%2F" in classic


def test_reserved_characters_are_encoded_and_decode_back():
    repo = "https://git.example.edu/course/maps.git"
    link = L.nbgitpuller_link(HUB, repo, "term/2027 spring", "exercises/ex01 a&b#c.ipynb")
    query = urlsplit(link).query
    # No raw separator may leak into a value: exactly three parameters.
    assert query.count("&") == 2 and "#" not in link and " " not in link
    assert "branch=term%2F2027%20spring" in query and "a%26b%23c" in query
    assert parse_qs(query, strict_parsing=True) == {
        "repo": [repo], "branch": ["term/2027 spring"],
        "urlpath": ["lab/tree/maps/exercises/ex01 a&b#c.ipynb"]}     # clone folder: no .git


@pytest.mark.parametrize("kwargs, error, message", [
    (dict(hub="hub.example.edu"), ValueError, "hub must be an http"),
    (dict(hub=None), TypeError, "hub must be a URL string"),
    (dict(repo="git@github.com:o/r.git"), ValueError, "repo must be an http"),
    (dict(branch=""), ValueError, "branch must be a non-empty"),
    (dict(path=" "), ValueError, "path must be a non-empty"),
    (dict(interface="classic"), ValueError, "interface must be 'lab' or 'notebook'"),
    (dict(repo="https://github.com/"), ValueError, "repo must name a repository"),
])
def test_bad_arguments_are_named(kwargs, error, message):
    args = dict(hub=HUB, repo=REPO, branch="main", path="exercises/ex01_x.ipynb") | kwargs
    with pytest.raises(error, match=message):
        L.nbgitpuller_link(**args)


def test_one_link_per_exercise_from_the_books_config(tmp_path):
    config = tmp_path / "_config.yml"
    config.write_text("repository:\n  url: https://github.com/o/course\n  branch: term-2027\n")
    repo = L.repository_of(config)
    assert repo == L.Repository("https://github.com/o/course", "term-2027")
    names = sorted(p.name for p in (ROOT / "exercises").glob("ex[0-9][0-9]_*.ipynb"))
    links = L.exercise_links(HUB, repo)
    assert [link.notebook for link in links] == names and len(names) >= 9
    for link in links:
        q = parse_qs(urlsplit(link.url).query)
        assert q["urlpath"] == [f"lab/tree/course/exercises/{link.notebook}"]
        assert (q["repo"], q["branch"]) == (["https://github.com/o/course"], ["term-2027"])
        assert link.notebook.startswith(link.exercise)
    (tmp_path / "none.yml").write_text("title: x\n")
    with pytest.raises(ValueError, match="no repository.url"):
        L.repository_of(tmp_path / "none.yml")


def test_the_guide_lists_the_links_the_command_prints(capsys):
    from lmgrade.__main__ import main

    assert main(["links", "--hub", HUB]) == 0
    printed = [line.split()[1] for line in capsys.readouterr().out.splitlines()]
    guide = (ROOT / "book" / "lecturers_guide.md").read_text(encoding="utf-8")
    listed = re.findall(r"\]\((https://hub\.example\.edu/hub/user-redirect/git-pull\?[^)]+)\)",
                        guide)
    assert printed and listed == printed, (
        "the lecturer's guide's table of links is stale: replace it with the output of "
        "`python -m lmgrade links --hub https://hub.example.edu --markdown`")
    assert main(["links", "--hub", HUB, "--markdown"]) == 0
    assert capsys.readouterr().out in guide                  # the table, verbatim
    assert main(["links", "--hub", "hub.example.edu"]) == 2
    assert "hub must be an http(s) URL" in capsys.readouterr().err
