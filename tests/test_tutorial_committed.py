"""The readers of the committed Push-T results that notebooks 07 and 08 use
(``tutorial/committed.py``): the structural check they assert, on every committed paired file
and on rows that break it, and the lines they print."""

import pytest

from minipusht.report import RESULTS_DIR, read_csv
from tutorial import committed

PAIRED = sorted(RESULTS_DIR.glob("*_paired.csv")) + [RESULTS_DIR / "knn_versus_learned.csv"]


@pytest.mark.parametrize("path", PAIRED, ids=[p.stem for p in PAIRED])
def test_every_committed_paired_row_has_the_verdict_of_its_interval(path):
    for row in read_csv(path):
        committed.checked(row)


def test_a_verdict_against_its_interval_or_a_mean_outside_it_is_refused():
    row = {"method": "mip", "baseline": "regression", "value": "score", "pairs": "3",
           "diff": "0.05", "low": "-0.01", "high": "0.11", "verdict": "level"}  # fmt: skip
    assert committed.checked(row) is row
    with pytest.raises(AssertionError, match="verdict against its interval"):
        committed.checked(row | {"verdict": "better"})
    with pytest.raises(AssertionError, match="verdict against its interval"):
        committed.checked(row | {"low": "0.01", "diff": "0.06"})
    with pytest.raises(AssertionError, match="outside its interval"):
        committed.checked(row | {"diff": "0.2"})


def test_a_paired_line_names_the_compared_column_and_a_missing_row_is_an_error(capsys):
    committed.print_paired("stabilise", comparison="minus delta 0", method="mip", delta="0.1",
                           value="score")  # fmt: skip
    assert capsys.readouterr().out.strip().startswith("delta 0.1 minus delta 0.0, score: ")
    committed.print_paired("stabilise", comparison="minus RR", method="mip", delta="0.1",
                           value="score")  # fmt: skip
    assert capsys.readouterr().out.strip().startswith("mip minus residual_regression, score: ")
    with pytest.raises(AssertionError, match="no row with"):
        committed.paired("stabilise", method="no such policy")


def test_another_tasks_numbers_are_set_beside_ours_only_as_changes_from_the_baseline(capsys):
    committed.beside_paper("variants", "label", "mip", "paper_tool_hang_success")
    lines = capsys.readouterr().out.splitlines()
    rows = {r["label"]: r for r in read_csv(RESULTS_DIR / "variants.csv")}
    ours = float(rows["mip_obs"]["success_mean"]) - float(rows["mip"]["success_mean"])
    theirs = float(rows["mip_obs"]["paper_tool_hang_success"]) - float(
        rows["mip"]["paper_tool_hang_success"]
    )
    labels = [ln[2:30].strip() for ln in lines[1:]]  # "  <label, 28 wide> <ours> | <theirs>"
    line = lines[1 + labels.index("mip_obs")]
    assert line[30:].split()[0] == f"{ours:+.2f}" and f"| {theirs:+.2f} " in line
    with_paper = [k for k, r in rows.items() if r["paper_tool_hang_success"] and k != "mip"]
    assert labels == with_paper, "one line per row with a paper number, the baseline left out"
