"""The claims registry (``toyexp.plumbing.claims``) against the README and the tree: the README's
table is the registry's, every claim ID appears once, and every command, result file and notebook
a row names exists (commands are parsed by their own CLI's parser, so a renamed option fails
here)."""

import importlib.util
import re
import shlex
from decimal import ROUND_HALF_EVEN, ROUND_HALF_UP, Decimal
from pathlib import Path

import pytest

from toyexp.plumbing import claims
from toyexp.plumbing.claims_list import CLAIMS

IDS = ["T1", "T2", "T3", "T4", "E1", "E2", "E3", "M1", "M2", "M3", "C1", "C2", "C3", "C4",
       "A1", "A2", "A3", "A4", "R1", "R2", "P1", "P2", "P3", "P4", "P5", "D1", "S1"]  # fmt: skip
CLAIMS_MD = claims.REPO.parent / "shared" / "CLAIMS.md"  # beside a checkout, when present


def test_the_readme_claims_table_is_the_registrys():
    """Edit ``toyexp/plumbing/claims_list.py``, then ``python -m toyexp.plumbing.claims
    --write``."""
    assert claims.readme_table(claims.README.read_text()) == claims.table()


def test_every_claim_id_once_in_the_claims_list_order():
    assert [c.id for c in CLAIMS] == IDS
    if CLAIMS_MD.exists():
        text = CLAIMS_MD.read_text()
        assert all(f"**{i}**" in text for i in IDS)


def _parse(command: str) -> None:
    """Parse ``command`` with its CLI's own parser (exits 2 on an unknown option)."""
    argv = shlex.split(command)
    assert argv[:2] == ["python", "-m"], command
    module, args = argv[2], argv[3:]
    assert importlib.util.find_spec(module) is not None, f"no module {module}"
    if module == "minipusht":
        from minipusht.__main__ import build_parser

        build_parser().parse_args(args)
    elif module == "toyexp":
        from toyexp.__main__ import parse_args

        parse_args(args)
    elif module == "theory":
        from theory.__main__ import parse_args

        parse_args(args)


@pytest.mark.parametrize("claim", CLAIMS, ids=[c.id for c in CLAIMS])
def test_every_command_file_and_notebook_named_exists(claim):
    for command in claim.commands:
        _parse(command)
    paths = [*claim.results, claim.notebook, claim.section.split("#")[0]]
    for path in filter(None, paths):
        assert (claims.REPO / path).exists(), f"{claim.id}: {path} does not exist"
    assert claim.verdict.startswith(("**", "*")), f"{claim.id}: the verdict leads in bold"


def github_anchor(heading: str) -> str:
    """The anchor GitHub gives a markdown heading: lower case, punctuation but hyphens and
    underscores dropped, spaces to hyphens."""
    text = heading.strip().lstrip("#").strip().lower()
    return "".join(c for c in text if c.isalnum() or c in "-_ ").replace(" ", "-")


def test_github_anchor_of_a_heading():
    assert github_anchor("### M1: flow's sampling noise (`mean_action`)") == (
        "m1-flows-sampling-noise-mean_action"
    )
    assert (
        github_anchor("## P1: five objectives in closed loop")
        == "p1-five-objectives-in-closed-loop"
    )


@pytest.mark.parametrize("claim", [c for c in CLAIMS if "#" in c.section], ids=lambda c: c.id)
def test_every_section_link_lands_on_a_heading(claim):
    path, anchor = claim.section.split("#")
    headings = [line for line in (claims.REPO / path).read_text().splitlines()
                if line.startswith("#")]  # fmt: skip
    anchors = {github_anchor(h) for h in headings}
    assert anchor in anchors, f"{claim.id}: no heading of {path} has the anchor #{anchor}"


def test_write_readme_replaces_only_the_table(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"head\n{claims.BEGIN}\nold\n{claims.END}\ntail\n")
    assert claims.write_readme(readme)
    text = readme.read_text()
    assert text.startswith("head\n") and text.endswith(f"{claims.END}\ntail\n")
    assert claims.readme_table(text) == claims.table()
    assert not claims.write_readme(readme)  # nothing left to change
    with pytest.raises(ValueError, match="markers"):
        claims.readme_table("no table here")


def test_cells_stay_short():
    """A claims-table cell is two or three sentences; the full numbers live in the results."""
    for c in CLAIMS:
        assert len(c.ours) <= 420, f"{c.id}: 'ours' is {len(c.ours)} characters"
        assert Path(c.section.split("#")[0]).suffix in ("", ".md"), c.id


# A measured number in an "ours" cell: a decimal fraction (counts of seeds, episodes, steps and
# states are integers, and percentages are rounded shares of such counts, so neither is read).
MEASURED = re.compile(r"(?<![\w.])[+-]?\d+\.\d+")
FILE_NUMBER = re.compile(r"[+-]?\d+\.\d+(?:e[+-]?\d+)?")


def _result_numbers(claim) -> list[Decimal]:
    """Every decimal number in the committed files behind ``claim``: each CSV it names and the
    CSVs of the same study beside it (``p1_summary.csv`` -> ``p1*.csv``), each README it names
    and the CSVs in that README's folder."""
    texts = []
    for name in claim.results:
        path = claims.REPO / name
        if path.suffix == ".csv":
            texts += [p.read_text() for p in path.parent.glob(path.stem.split("_")[0] + "*.csv")]
        elif path.suffix == ".md":
            texts += [path.read_text()] + [p.read_text() for p in path.parent.glob("*.csv")]
    return [Decimal(s) for text in texts for s in FILE_NUMBER.findall(text)]


def _rounds_to(value: Decimal, shown: str) -> bool:
    """``value`` written to ``shown``'s decimals (half up or half even: a CSV's 0.0255 may be
    written 0.026 or 0.025) is ``shown``, up to its sign (a difference may be quoted either
    way round)."""
    quantum = Decimal(1).scaleb(-len(shown.split(".")[1]))
    target = abs(Decimal(shown))
    return any(abs(value).quantize(quantum, rounding=r) == target
               for r in (ROUND_HALF_UP, ROUND_HALF_EVEN))  # fmt: skip


@pytest.mark.parametrize("claim", CLAIMS, ids=[c.id for c in CLAIMS])
def test_every_number_in_a_claims_ours_cell_is_in_its_committed_results(claim):
    """The registry's numbers are copied by hand from the committed results: each decimal in
    the "ours" cell must be some number of those results, written to the cell's precision. A
    regenerated result that moves a number, or a typo in the cell, fails here."""
    numbers = _result_numbers(claim)
    assert numbers, f"{claim.id}: no committed numbers behind it"
    missing = [s for s in MEASURED.findall(claim.ours)
               if not any(_rounds_to(v, s) for v in numbers)]  # fmt: skip
    assert not missing, f"{claim.id}: {missing} are in no file of {claim.results}"
