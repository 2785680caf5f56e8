"""The grading command (``python -m tutorial.grade``) and the strict mode of ``checks.run``.

What is tested how:

* the command's outcomes (passed, wrong with the hint, not attempted, not run after an error or
  a dead kernel), its totals and exit status: a synthetic notebook written into ``tmp_path``;
* a committed student notebook grades all "not attempted" and exits 1, its solutions notebook
  all "passed": notebook 05, the cheapest pair, executed once each by the command;
* every other notebook, statically: the student and the solutions notebook declare the same
  exercises, every answer a student notebook hands to a check is still the stub, and every
  solutions notebook turns strict mode on before its first check, so that the nbval run of
  ``tutorial/solutions/`` (already in the suite) fails on a stub left in or a wrong answer; a
  notebook without a solutions copy (08, the reproduction report) has no exercise;
* ``run`` in strict mode and its JSON-lines channel: unit tests.
"""

import ast
import json
from pathlib import Path

import nbformat
import pytest

from tutorial import grade
from tutorial.checks import LOG_ENV, STRICT_ENV, NotAttempted, practice, run, strict
from tutorial.checks.taxonomy import check_sf_l1_optimum

TUTORIAL = Path(__file__).resolve().parents[1] / "tutorial"
STUDENT = sorted(TUTORIAL.glob("[0-9][0-9]_*.ipynb"))
SOLUTIONS = TUTORIAL / "solutions"
#: the notebooks with coursework: those with a solutions copy (the others must have no exercise)
COURSEWORK = [p for p in STUDENT if (SOLUTIONS / p.name).exists()]


def _stub(*_):
    raise NotImplementedError


# --- strict mode and the outcome channel ---------------------------------------------------


def test_run_is_friendly_by_default_and_strict_on_request(capsys, monkeypatch):
    monkeypatch.delenv(STRICT_ENV, raising=False)
    assert run(check_sf_l1_optimum, _stub) is False
    assert "not attempted yet" in capsys.readouterr().out
    strict()
    try:
        with pytest.raises(NotAttempted, match="check_sf_l1_optimum: not attempted"):
            run(check_sf_l1_optimum, _stub)
    finally:
        strict(False)
    monkeypatch.setenv(STRICT_ENV, "1")
    with pytest.raises(NotAttempted):
        run(check_sf_l1_optimum, _stub)


def test_practice_is_never_logged_and_fails_a_stub_only_after_strict(capsys, tmp_path, monkeypatch):
    log = tmp_path / "log.jsonl"
    monkeypatch.setenv(LOG_ENV, str(log))
    monkeypatch.setenv(STRICT_ENV, "1")  # as under the grading command: practice stays friendly
    assert practice(check_sf_l1_optimum, _stub) is False
    assert "not attempted yet (practice, not graded)" in capsys.readouterr().out
    assert practice(check_sf_l1_optimum, lambda o: o.sign()) is True
    with pytest.raises(AssertionError):
        practice(check_sf_l1_optimum, lambda o: 0.7 * o)
    assert not log.exists(), "practice wrote to the grading command's log"
    strict()
    try:
        with pytest.raises(NotAttempted, match="practice"):
            practice(check_sf_l1_optimum, _stub)
    finally:
        strict(False)
    cells = [nbformat.v4.new_code_cell("practice(check_sf_l1_optimum, f)\nrun(check_x, g)")]
    assert list(grade.exercises(nbformat.v4.new_notebook(cells=cells))) == ["check_x"]


def test_run_writes_one_json_line_per_check(tmp_path, monkeypatch):
    log = tmp_path / "log.jsonl"
    monkeypatch.setenv(LOG_ENV, str(log))
    monkeypatch.delenv(STRICT_ENV, raising=False)
    run(check_sf_l1_optimum, lambda o: o.sign())
    run(check_sf_l1_optimum, _stub)
    with pytest.raises(AssertionError):
        run(check_sf_l1_optimum, lambda o: 0.7 * o)
    with pytest.raises(TypeError):
        run(check_sf_l1_optimum, lambda: None)
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    assert [r["outcome"] for r in rows] == ["passed", "not attempted", "wrong", "wrong"]
    assert "squared" in rows[2]["hint"] and rows[3]["hint"].startswith("TypeError:")
    assert all(r["exercise"] == "check_sf_l1_optimum" for r in rows)


# --- the command on a synthetic notebook ---------------------------------------------------

CELLS = [
    "import os\n"
    "from tutorial.checks import run\n"
    "from tutorial.checks.expressivity import check_periods_in_band\n"
    "from tutorial.checks.lipschitz import check_log_norm\n"
    "from tutorial.checks.ridge import check_solve_ridge, check_t_star_for_keep\n"
    "from tutorial.checks.taxonomy import check_sf_l1_optimum\n"
    "open('cwd.txt', 'w').write(os.getcwd())\n"
    "open('quick.txt', 'w').write(str(os.environ.get('TUTORIAL_QUICK')))",
    "run(check_sf_l1_optimum, lambda o: o.sign())",
    "run(check_periods_in_band, lambda low, high: 1 / low - 1 / high)  # forgot the 2 pi",
    "def my_log_norm(a):\n    raise NotImplementedError\n\n\nrun(check_log_norm, my_log_norm)",
    "undefined_name\nrun(check_t_star_for_keep, lambda v, keep: 0.5)",
    "os._exit(1)  # the kernel dies",
    "run(check_solve_ridge, None)",
]


def test_grade_reports_each_outcome_and_exits_1(tmp_path, capsys):
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(c) for c in CELLS])
    path = tmp_path / "synthetic.ipynb"
    nbformat.write(nb, path)
    assert grade.main([str(path), "--timeout", "120"]) == 1
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == str(path)
    outcomes = dict(line.strip().split(": ", 1) for line in lines[1:6])
    assert outcomes["check_sf_l1_optimum"] == "passed"
    assert outcomes["check_periods_in_band"].startswith("wrong: periods_in_band(0.01, 0.1)")
    assert "count the periods of sin over the u-range" in outcomes["check_periods_in_band"]
    assert outcomes["check_log_norm"] == "not attempted"
    assert outcomes["check_t_star_for_keep"] == (
        "not run: its check cell failed before the check (NameError)"
    )
    assert outcomes["check_solve_ridge"] == "not run: the kernel died before its check cell ran"
    assert lines[6:] == ["  1/5 passed", "total: 1/5 exercises passed in 1 notebook(s)"]
    assert (tmp_path / "cwd.txt").read_text() == str(tmp_path)  # run in the notebook's folder
    assert (tmp_path / "quick.txt").read_text() == "None"  # the full budget, not the tiny one


def test_grade_times_out_per_notebook(tmp_path, capsys):
    cells = ["from tutorial.checks import run", "import time\ntime.sleep(60)",
             "run(check_x, None)"]  # fmt: skip
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(c) for c in cells])
    nbformat.write(nb, tmp_path / "slow.ipynb")
    assert grade.main([str(tmp_path / "slow.ipynb"), "--timeout", "8"]) == 1
    assert "check_x: not run: the notebook did not finish within 8 s" in capsys.readouterr().out


def test_grade_refuses_an_unreadable_notebook_with_one_line(tmp_path, capsys):
    (tmp_path / "bad.ipynb").write_text("{not json")
    for path in (tmp_path / "missing.ipynb", tmp_path / "bad.ipynb"):
        assert grade.main([str(path)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and str(path) in err


# --- the committed notebooks ---------------------------------------------------------------


def test_a_committed_student_notebook_is_not_attempted_and_its_solutions_pass(capsys):
    """Notebook 05 (the cheapest pair, a few seconds each): executed by the command."""
    student, solutions = (
        TUTORIAL / "05_ridge_surrogate.ipynb",
        SOLUTIONS / "05_ridge_surrogate.ipynb",
    )
    assert grade.main([str(solutions)]) == 0
    out = capsys.readouterr().out
    assert out.count(": passed") == 3 and "3/3 passed" in out
    assert grade.main([str(student)]) == 1
    out = capsys.readouterr().out
    assert out.count(": not attempted") == 3 and "0/3 passed" in out


def _code(nb) -> list[ast.Module]:
    trees = []
    for cell in nb.cells:
        if cell.cell_type == "code":
            lines = [
                ln for ln in cell.source.splitlines() if not ln.lstrip().startswith(("%", "!"))
            ]
            trees.append(ast.parse("\n".join(lines)))
    return trees


def _is_stub(node) -> bool:
    """A function whose body is ``raise NotImplementedError`` (after a docstring), or None."""
    if isinstance(node, ast.Constant):
        return node.value is None
    body = [
        s for s in node.body if not (isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant))
    ]
    return (
        len(body) == 1
        and isinstance(body[0], ast.Raise)
        and ast.unparse(body[0].exc).removesuffix("()") == "NotImplementedError"
    )


@pytest.mark.parametrize("notebook", STUDENT, ids=[p.stem for p in STUDENT])
def test_a_notebook_without_a_solutions_copy_has_no_exercise(notebook):
    if notebook in COURSEWORK:
        return
    nb = nbformat.read(notebook, 4)
    assert not grade.exercises(nb), f"{notebook.name} has exercises but no solutions copy"
    assert not any("NotImplementedError" in c.source for c in nb.cells if c.cell_type == "code")


@pytest.mark.parametrize("student", COURSEWORK, ids=[p.stem for p in COURSEWORK])
def test_every_student_notebook_is_all_stubs_and_matches_its_solutions(student):
    nb, solved = nbformat.read(student, 4), nbformat.read(SOLUTIONS / student.name, 4)
    names = list(grade.exercises(nb))
    assert names and names == list(grade.exercises(solved))
    definitions = {}
    for tree in _code(nb):
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef):
                definitions[node.name] = node
            elif isinstance(node, ast.Assign) and len(node.targets) == 1:
                if isinstance(node.targets[0], ast.Name):
                    definitions[node.targets[0].id] = node.value
    calls = [
        node
        for tree in _code(nb)
        for node in ast.walk(tree)
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "run"
    ]
    assert len(calls) == len(names)
    for call in calls:  # the first answer is the student's, so is every other function handed
        answers = [call.args[1]] + [
            a
            for a in call.args[2:]
            if isinstance(definitions.get(getattr(a, "id", None)), ast.FunctionDef)
        ]
        for arg in answers:
            assert isinstance(arg, ast.Name) and _is_stub(definitions[arg.id]), (
                f"{student.name}: {ast.unparse(call)} is handed {ast.unparse(arg)}, not a stub"
            )


@pytest.mark.parametrize("student", COURSEWORK, ids=[p.stem for p in COURSEWORK])
def test_every_solutions_notebook_is_strict_before_its_first_check(student):
    nb = nbformat.read(SOLUTIONS / student.name, 4)
    code = [c.source for c in nb.cells if c.cell_type == "code"]
    assert "strict()" in code[0].splitlines() and "run(" not in code[0]
    assert not any("strict(False)" in c for c in code)
    assert "strict()" not in nbformat.read(student, 4).cells[0].source
