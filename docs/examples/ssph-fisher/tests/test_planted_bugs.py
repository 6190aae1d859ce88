"""Seven planted bugs in the Fisher–KPP operator, each caught by a check that needs no closed form.

The table (bug × check) is printed; ``python docs/examples/ssph-fisher/planted_bugs.py``
prints the same.  What it shows: check_against_reference catches every bug; the
structural checks (Galerkin projection, deterministic reduction, linear fields,
particle order) judge how the core treats the terms written, so a wrong term
passes them — they are there for the core's bugs, not the physics'.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ssph_fisher import planted_bugs  # noqa: E402


def test_every_planted_bug_is_caught_and_the_correct_operator_passes():
    rows = planted_bugs.table()
    print()
    print(planted_bugs.markdown(rows))
    correct, bugs = rows[0], rows[1:]
    assert correct["operator"] == "fisher-kpp"
    assert set(correct["results"].values()) == {"passed"}, correct
    assert len(bugs) == len(planted_bugs.BUGS) >= 6
    for row in bugs:
        assert "caught" in row["results"].values(), f"{row['bug']} passes every check: {row['results']}"
        assert row["results"]["check_against_reference"] == "caught", row
