"""The timing command (``python -m tutorial.timing``): one row per run, ``FULL = True`` really
set, the kernel's CPU time read, a raising cell listed, a bad notebook refused in one line."""

import csv

import nbformat
import pytest

from tutorial import timing


def _notebook(folder):
    cells = [
        # the FULL line below others in its cell, as in the notebooks
        nbformat.v4.new_code_cell("import time\nFULL = False  # True: more"),
        # the kernel's working directory is the notebook's folder
        nbformat.v4.new_code_cell("open('seen.txt', 'a').write(f'{FULL} ')"),
        nbformat.v4.new_code_cell("t = time.process_time()\n"
                                  "while time.process_time() - t < 0.3:\n    pass"),
        nbformat.v4.new_code_cell("raise ValueError('a stub left raising')"),
    ]  # fmt: skip
    path = folder / "tiny.ipynb"
    nbformat.write(nbformat.v4.new_notebook(cells=cells), path)
    return path


def test_timing_runs_each_notebook_as_committed_and_with_full(tmp_path):
    path = _notebook(tmp_path)
    out = tmp_path / "out"
    assert timing.main([str(path), "--full", "--keep", "--quiet", "--out", str(out)]) == 0
    executed = nbformat.read(out / "executed" / "tiny_full.ipynb", as_version=4)
    assert executed.cells[0].source.splitlines()[1] == "FULL = True  # True: more"
    assert (tmp_path / "seen.txt").read_text().split() == ["False", "True"]
    with open(out / "timing.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [row["full"] for row in rows] == ["False", "True"]
    for row in rows:
        assert float(row["cpu_s"]) >= 0.3  # the busy cell's 0.3 s of process time at least
        assert float(row["wall_s"]) >= float(row["cpu_s"]) / 4  # one kernel, few threads
        assert row["errors"] == "3" and row["stopped"] == ""
    assert "cpu_capability" in (out / "run.txt").read_text()


@pytest.mark.parametrize("name", [f"0{i}" for i in range(7)])
def test_every_notebook_with_budgets_can_be_timed_with_full(name):
    """Notebooks 00-06 have larger budgets behind ``FULL``: ``--full`` must reach each one."""
    (path,) = (timing.ROOT / "tutorial").glob(f"{name}_*.ipynb")
    nb = nbformat.read(path, as_version=4)
    assert timing.set_full(nb)
    assert any(line.startswith("FULL = True") for c in nb.cells for line in c.source.split("\n"))


def test_a_notebook_without_a_full_line_is_timed_once(tmp_path):
    path = tmp_path / "plain.ipynb"
    nbformat.write(nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("x = 1")]), path)
    assert timing.measure(path, full=True, timeout=60) is None
    assert timing.measure(path, full=False, timeout=60)["errors"] == ""


def test_an_unreadable_notebook_exits_2_with_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        timing.main([str(tmp_path / "missing.ipynb"), "--out", str(tmp_path)])
    assert exit_info.value.code == 2
    assert capsys.readouterr().err.strip().startswith("python -m tutorial.timing: no such")
