"""The reproduction check (``python -m toyexp.plumbing.claims --check``) on a fake claim whose
command takes seconds, and the registry of checks (``toyexp.plumbing.checks_list``) against the
claims and the committed results.

The fake command writes a seeded table, a paired table and its run record (with this
machine) the way every project command does; a copy of its output stands for the committed
results. On it: identical -> exit 0; a changed committed number -> DIFFERS, exit 1; another
recorded machine, or none -> verdict mode, exit 0 when the predicate holds and 1 when not; an
unknown ID -> exit 2 on one line."""

import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from toyexp.plumbing import checks, claims, claims_check, records
from toyexp.plumbing.checks import (
    Cell,
    Check,
    Count,
    Level,
    Lowest,
    Rerun,
    compare_csv,
    where,
)
from toyexp.plumbing.checks_list import CHECKS
from toyexp.plumbing.claims_list import CLAIMS

FAKE = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    import numpy as np
    from toyexp.plumbing import records

    out = Path(sys.argv[sys.argv.index("--out") + 1])
    gen = np.random.default_rng(0)
    rows = [{"method": m, "seed": s, "score": float(gen.random()), "train_s": time.time()}
            for m in ("a", "b") for s in (0, 1, 2)]
    records.write_csv(out / "fake_runs.csv", rows)
    records.write_csv(out / "fake_paired.csv", [{"method": "b", "baseline": "a",
                                                 "diff": 0.25, "verdict": "better"}])
    records.write_run_txt(out, ["python", *sys.argv], name="fake_run.txt")
    """
)


@pytest.fixture(scope="module")
def fake_output(tmp_path_factory) -> Path:
    """The fake command's script and its output on this machine, made once per module."""
    folder = tmp_path_factory.mktemp("fake")
    (folder / "fake_table.py").write_text(FAKE)
    out = folder / "out"
    subprocess.run([sys.executable, str(folder / "fake_table.py"), "--out", str(out)],
                   check=True, env=claims_check._env())  # fmt: skip
    return folder


@pytest.fixture
def fake(tmp_path, monkeypatch, fake_output):
    """``(check, committed folder)``: a fake claim ``X1`` whose committed results are the
    fake command's output on this machine (``checks.REPO`` points at ``tmp_path``)."""
    script = Path(shutil.copy(fake_output / "fake_table.py", tmp_path))
    committed = Path(shutil.copytree(fake_output / "out", tmp_path / "committed"))
    monkeypatch.setattr(checks, "REPO", tmp_path)
    rerun = Rerun(f"python {script} --out {{out}}", ("committed/fake_*.csv",),
                  "committed/fake_run.txt")  # fmt: skip
    holds = Cell("committed/fake_paired.csv", where(method="b"), "verdict", "==", "better")
    return Check((rerun,), (holds,), "seconds"), committed


def check(capsys, chosen, ids=("X1",)):
    """Run the check of ``chosen`` (claim X1) and X2 (no cheap check): (exit code, stdout)."""
    registry = {"X1": chosen, "X2": Check(why_not="it needs hours of training")}
    code = claims_check.run_checks(list(ids), checks=registry)
    return code, capsys.readouterr().out


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, (old, text)
    path.write_text(text.replace(old, new, 1))


def test_identical_on_the_same_machine(fake, capsys):
    """Bit for bit, though ``train_s`` (wall-clock time, not compared) differs in every row."""
    code, out = check(capsys, fake[0])
    assert code == 0, out
    assert out.startswith("X1  identical (13 numbers, same machine: "), out


def test_a_changed_committed_number_differs(fake, capsys):
    chosen, committed = fake
    runs = committed / "fake_runs.csv"
    line = runs.read_text().splitlines()[2]  # line 3 of the file: method a, seed 1
    score = line.split(",")[2]
    _edit(runs, f",{score},", f",{float(score) + 1e-9!r},")
    code, out = check(capsys, chosen)
    assert code == 1, out
    assert "X1  DIFFERS on the same machine: 1 of 13 numbers" in out, out
    assert "(first: committed/fake_runs.csv:3:score)" in out and "(verdict holds)" in out, out


def test_a_changed_label_is_a_row_the_committed_file_lacks(fake, capsys):
    chosen, committed = fake
    _edit(committed / "fake_paired.csv", "b,a,", "b,c,")
    code, out = check(capsys, chosen)
    assert code == 1 and "fake_paired.csv: 1 rows not in the committed file" in out, out


def test_a_changed_verdict_cell_differs(fake, capsys):
    chosen, committed = fake
    _edit(committed / "fake_paired.csv", ",better", ",level")
    code, out = check(capsys, chosen)
    assert code == 1, out
    assert "1 verdict / status cells changed (first: committed/fake_paired.csv:2:verdict)" in out


@pytest.mark.parametrize("holds, code", [("better", 0), ("worse", 1)])
def test_another_recorded_machine_judges_the_verdict(fake, capsys, holds, code):
    chosen, committed = fake
    here = records.read_machine(committed / "fake_run.txt")
    _edit(committed / "fake_run.txt", f"cpu {here['cpu']}\n", "cpu Another CPU\n")
    predicate = Cell("committed/fake_paired.csv", where(method="b"), "verdict", "==", holds)
    got, out = check(capsys, Check(chosen.reruns, (predicate,), "seconds"))
    assert got == code, out
    assert out.startswith("X1  other machine (committed: Another CPU "), out
    if code == 0:
        assert "verdict holds; numbers moved: none of 13 numbers" in out, out
    else:
        assert "verdict CHANGED: fake_paired.csv [method=b] verdict == worse now false" in out


def test_a_record_without_machine_is_another_machine(fake, capsys):
    chosen, committed = fake
    record = committed / "fake_run.txt"
    record.write_text("\n".join(record.read_text().splitlines()[:2]) + "\n")  # command, commit
    code, out = check(capsys, chosen)
    assert code == 0 and out.startswith("X1  other machine (committed: unknown, here: "), out


def test_a_version_that_differs_is_named(fake, capsys):
    chosen, committed = fake
    here = records.read_machine(committed / "fake_run.txt")
    _edit(committed / "fake_run.txt", f"numpy {here['numpy']}\n", "numpy 0.0\n")
    code, out = check(capsys, chosen)
    assert code == 0 and f"(numpy 0.0 / {here['numpy']})" in out, out


def test_unknown_id_is_one_line_and_exit_2(fake, capsys):
    code = claims_check.run_checks(["X1", "T9"], checks={"X1": fake[0]})
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "'T9' (valid: X1)" in err, err
    with pytest.raises(SystemExit) as exit_:
        claims.main(["--check", "T9"])
    assert exit_.value.code == 2


def test_not_checkable_and_failing_commands(fake, capsys):
    chosen, _ = fake
    code, out = check(capsys, chosen, ("X1", "X2"))
    assert code == 0, out
    assert "X2  not checkable cheaply: it needs hours of training" in out
    broken = Rerun("python -c 'raise SystemExit(3)' --out {out}", chosen.reruns[0].compare,
                   chosen.reruns[0].record)  # fmt: skip
    code, out = check(capsys, Check((broken,), chosen.holds, "seconds"))
    assert code == 1 and "X1  FAILED: " in out and "exited 3" in out, out


def test_a_study_with_policies_to_train_is_not_checkable(fake, capsys, monkeypatch):
    """A Push-T rerun first lists its zoo policies; one that would train stops it there."""
    chosen, _ = fake
    listing = ["cached    0.6 min  regression seed 0", "missing            mip (H=8) seed 1"]
    calls = []

    def listed(argv, **kwargs):
        calls.append(argv[1:])
        return subprocess.CompletedProcess(argv, 0, stdout="\n".join(listing), stderr="")

    monkeypatch.setattr(claims_check.subprocess, "run", listed)
    committed = chosen.reruns[0]
    study = Rerun("python -m minipusht chunk --seeds 0 1 2 --out {out}", committed.compare,
                  committed.record)  # fmt: skip
    code, out = check(capsys, Check((study,), chosen.holds, "minutes"))
    assert code == 0 and out.startswith(
        "X1  not checkable cheaply: 1 of the 2 policies of `chunk` are neither shipped nor cached"
        " (first: mip (H=8) seed 1)"
    ), out
    assert calls == [["-m", "minipusht", "zoo", "--study", "chunk", "--list", "--seeds",
                      "0", "1", "2"]]  # fmt: skip


def test_compare_csv_matches_rows_by_labels_and_order(tmp_path):
    old, new = tmp_path / "old.csv", tmp_path / "new.csv"
    old.write_text("m,s,x,train_s\na,0,1.0,5\na,1,nan,5\nb,0,2.0,5\n")
    new.write_text("m,s,x,train_s\nb,0,2.0,9\na,0,1.0,9\na,1,nan,9\n")  # reordered
    diff = compare_csv(old, new, "t.csv")
    assert diff.identical and diff.numbers == 6, diff
    new.write_text("m,s,x\nb,0,2.5\n")  # one row, a new number, no timing column
    diff = compare_csv(old, new, "t.csv", partial=True)
    assert (diff.differing, diff.first, diff.problems) == (1, "t.csv:4:x", ()), diff
    assert diff.max_rel == pytest.approx(0.2)
    assert compare_csv(old, new, "t.csv").problems == ("t.csv: 2 rows not regenerated",)
    old.write_text("m,verdict,x\na,better,1\n")
    new.write_text("m,verdict,x\na,level,1\n")  # an outcome, not a label: the row still matches
    diff = compare_csv(old, new, "t.csv")
    assert (diff.outcomes, diff.first_outcome, diff.problems) == (1, "t.csv:2:verdict", ())


def test_predicates_on_a_table():
    table = [{"o": "a", "g": "1", "y": "0.5"}, {"o": "b", "g": "1", "y": "0.7"},
             {"o": "a", "g": "2", "y": "0.9"}, {"o": "b", "g": "2", "y": "0.4"}]  # fmt: skip
    read = lambda path: table  # noqa: E731
    assert Cell("t", where(o="a"), "y", "<", 1.0).failure(read) == ""
    assert Cell("t", where(o="a"), "y", "<", 0.9).failure(read) == "y is 0.9"
    assert Cell("t", where(o="z"), "y", "<", 1.0).failure(read) == "no row matches"
    assert (
        Cell("t", where(o="a", g=1), "y", ">", than=where(o="b", g=1), factor=0.5).failure(read)
        == ""
    )
    assert Cell("t", where(o="a", g=1), "y", ">", than=where(o="b", g=1)).failure(read)
    assert Count("t", where(g=(1, 2)), "==", 4).failure(read) == ""
    assert Lowest("t", "y", "o", "a", ("a", "b"), ("g",), 1).failure(read) == ""
    assert Lowest("t", "y", "o", "a", ("a", "b"), ("g",), 2).failure(read)


def test_level_is_within_the_seed_spread_of_the_lowest():
    """b is lower than a in group 1 by 0.2: level when the stds add to 0.2 or more, not below."""

    def table(std):
        return [{"o": "a", "g": "1", "y_mean": "0.5", "y_std": std},
                {"o": "b", "g": "1", "y_mean": "0.3", "y_std": "0.1"},
                {"o": "a", "g": "2", "y_mean": "0.1", "y_std": "0.0"},
                {"o": "b", "g": "2", "y_mean": "0.4", "y_std": "0.0"}]  # fmt: skip

    level = Level("t", "y", "o", "a", ("a", "b"), ("g",))
    assert level.failure(lambda path: table("0.1")) == ""
    assert level.failure(lambda path: table("0.05")) == "b lower in 1"


def test_read_machine_round_trip(tmp_path):
    path = records.write_run_txt(tmp_path, ["python", "-m", "x"], "seed 0")
    assert records.read_machine(path) == {k: str(v) for k, v in records.machine().items()}
    assert claims_check.same_machine(records.read_machine(path), records.machine())
    path.write_text("python -m x\ngit commit abc\n")
    assert records.read_machine(path) is None and records.read_machine(tmp_path / "no") is None


# The registry of checks against the claims and the committed results.


def test_every_claim_has_one_check_in_the_claims_order():
    assert list(CHECKS) == [c.id for c in CLAIMS]


@pytest.mark.parametrize("claim", list(CHECKS))
def test_every_check_names_committed_files_and_its_predicates_hold_on_them(claim):
    """Each rerun's compared files exist; each predicate reads a file a rerun regenerates
    and holds on the committed results (the verdict the check guards is the committed one)."""
    from test_claims import _parse

    check = CHECKS[claim]
    for rerun in check.reruns:
        assert rerun.committed(), f"{claim}: {rerun.compare} match no committed file"
        assert (checks.REPO / rerun.record).parent.is_dir(), rerun.record
        _parse(rerun.command.format(out="OUT"))
        if rerun.study():
            assert "--seeds" in rerun.command, f"{claim}: a study's rerun names its seeds"
    committed = lambda path: records.read_csv(checks.REPO / path)  # noqa: E731
    for predicate in check.holds:
        check.source(predicate.file)  # KeyError: no rerun regenerates it
        assert predicate.failure(committed) == "", f"{claim}: {predicate.text()}"
    assert check.holds or check.why_not, f"{claim}: a check judges a verdict"


def test_list_checks_prints_one_line_per_claim(capsys):
    claims.main(["--list-checks"])
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == list(CHECKS)
    assert "python -m toyexp.population --rows regression --out OUT" in lines[0]


def test_a_population_row_is_the_same_alone_or_after_another():
    """What ``--rows`` (T1's and T2's checks) rests on: each row seeds its own generators."""
    import torch

    from toyexp import population

    tiny = population.Config(n_train=64, steps=20, batch_size=32, n_samples=50)
    alone = population.measure("regression", tiny)
    population.measure("flow", tiny)
    after = population.measure("regression", tiny)
    for key, value in alone.items():
        same = torch.equal(value, after[key]) if torch.is_tensor(value) else value == after[key]
        assert same or (value != value and after[key] != after[key]), key  # NaN == NaN here
    with pytest.raises(SystemExit) as exit_:
        population.main(["--rows", "no_such_row"])
    assert exit_.value.code == 2
