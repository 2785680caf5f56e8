"""What a claim's reproduction check is made of (``toyexp.plumbing.claims_check`` runs them): the
commands that regenerate its numbers (``Rerun``), the predicates of its verdict (``Cell``,
``Count``, ``Lowest``), the ``Check`` that holds both, and ``compare_csv``, the cell-by-cell
comparison of a regenerated table with the committed one.

Numbers are compared cell by cell: rows are matched by their text cells (labels) and their
order among rows with the same labels, every other cell is a number. Wall-clock columns
(``TIMINGS``) are left out. Machine records (``records.read_machine``) agree when every field
of ``records.NUMERIC_FIELDS`` does; a missing record is an unknown machine, never the same.
"""

from __future__ import annotations

import glob
import math
import re
import shlex
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from toyexp.plumbing import records

REPO = Path(__file__).resolve().parents[2]  # where the committed files are
# Wall-clock columns: they measure the machine's load, not the method, so no rerun repeats them.
TIMINGS = re.compile(
    r"(train_s|eval_s|teacher_s|train_seconds|train_minutes|teacher_minutes|seconds"
    r"|time_vs_\w+)(_mean|_std)?"
)
# Text columns that are results, not labels (a paired verdict, a check's status): compared, and
# not used to match rows.
OUTCOMES = ("verdict", "status")
COSTS = ("seconds", "minutes", "tens of minutes")  # the classes ``--list-checks`` prints
OPS: dict[str, Callable] = {
    "<": lambda a, b: a < b,
    ">": lambda a, b: a > b,
    ">=": lambda a, b: a >= b,
    "==": lambda a, b: a == b,
    "!=": lambda a, b: a != b,
}
Where = tuple[tuple[str, tuple[str, ...]], ...]
Read = Callable[[str], list[dict]]  # committed path -> the rows to judge (regenerated ones)


def where(**columns: str | float | tuple) -> Where:
    """A row selection: each column equals the value (or one of the tuple's values), as text."""
    return tuple((k, tuple(map(str, v)) if isinstance(v, tuple) else (str(v),))
                 for k, v in columns.items())  # fmt: skip


def _select(rows: list[dict], sel: Where) -> list[dict]:
    return [r for r in rows if all(r.get(k) in values for k, values in sel)]


def _text(sel: Where) -> str:
    return ", ".join(f"{k}={'|'.join(v)}" for k, v in sel)


def _value(cell: str | None) -> float | str:
    """A cell as a number, else as its text (a short row's missing cell: ``""``)."""
    if cell is None:
        return ""
    try:
        return float(cell)
    except ValueError:
        return cell


@dataclass(frozen=True)
class Cell:
    """Every row of ``file`` selected by ``rows`` (at least one) has ``column`` ``op``
    ``value``; with ``than``, ``op`` ``factor`` times the same column of the one row ``than``
    selects. ``file`` is the committed path; the predicate reads the regenerated copy."""

    file: str
    rows: Where
    column: str
    op: str
    value: float | str | None = None
    than: Where = ()
    factor: float = 1.0

    def text(self) -> str:
        if self.than:
            bound = f"{self.factor:g} x [{_text(self.than)}]" if self.factor != 1 else (
                f"[{_text(self.than)}]")  # fmt: skip
        else:
            bound = str(self.value)
        return f"{Path(self.file).name} [{_text(self.rows)}] {self.column} {self.op} {bound}"

    def failure(self, read: Read) -> str:
        """'' when the predicate holds on ``read``'s tables, else what is false."""
        table = read(self.file)
        chosen = _select(table, self.rows)
        if not chosen:
            return "no row matches"
        bound = self.value
        if self.than:
            other = _select(table, self.than)
            if len(other) != 1:
                return f"{len(other)} rows match [{_text(self.than)}], not one"
            bound = self.factor * float(other[0][self.column])
        for row in chosen:
            got = row.get(self.column) or ""
            if not isinstance(bound, str):  # a number: compared as one
                got = _value(got)
                if not isinstance(got, float):
                    return f"{self.column} is {got!r}, not a number"
            if not OPS[self.op](got, bound):
                return f"{self.column} is {row.get(self.column)}"
        return ""


@dataclass(frozen=True)
class Count:
    """The number of rows of ``file`` selected by ``rows`` is ``op`` ``n``."""

    file: str
    rows: Where
    op: str
    n: int

    def text(self) -> str:
        return f"{Path(self.file).name}: rows [{_text(self.rows)}] {self.op} {self.n}"

    def failure(self, read: Read) -> str:
        found = len(_select(read(self.file), self.rows))
        return "" if OPS[self.op](found, self.n) else f"{found} rows"


@dataclass(frozen=True)
class _Among:
    """The rows of ``file`` whose ``by`` is one of ``among``, compared within each group by
    ``groups``: where the row whose ``by`` is ``label`` stands on ``column``."""

    file: str
    column: str
    by: str
    label: str
    among: tuple[str, ...]
    groups: tuple[str, ...]

    def grouped(self, read: Read, value: Callable[[dict], Any]) -> dict[tuple, dict[str, Any]]:
        """``{group key: {row[by]: value(row)}}``."""
        out: dict[tuple, dict[str, Any]] = {}
        for row in read(self.file):
            if row[self.by] in self.among:
                out.setdefault(tuple(row[g] for g in self.groups), {})[row[self.by]] = value(row)
        return out


@dataclass(frozen=True)
class Lowest(_Among):
    """In at least ``at_least`` of the groups of ``file`` by ``groups``, the row whose ``by`` is
    ``label`` has the lowest ``column`` of the rows whose ``by`` is one of ``among``."""

    at_least: int

    def text(self) -> str:
        return (f"{Path(self.file).name}: {self.by}={self.label} has the lowest {self.column} "
                f"in >= {self.at_least} groups by {', '.join(self.groups)}")  # fmt: skip

    def failure(self, read: Read) -> str:
        grouped = self.grouped(read, lambda row: float(row[self.column]))
        wins = sum(min(g, key=g.get) == self.label for g in grouped.values() if self.label in g)
        return "" if wins >= self.at_least else f"lowest in {wins} of {len(grouped)} groups"


@dataclass(frozen=True)
class Level(_Among):
    """In every group of ``file`` (a summary table) by ``groups``, the row whose ``by`` is
    ``label`` is level with the lowest of the rows whose ``by`` is one of ``among``: its
    ``{column}_mean`` exceeds the lowest one by at most the two rows' ``{column}_std`` added,
    i.e. no method is lower than ``label`` by more than the seeds scatter."""

    def text(self) -> str:
        return (f"{Path(self.file).name}: {self.by}={self.label} within the seed spread of the "
                f"lowest {self.column} in every group by {', '.join(self.groups)}")  # fmt: skip

    def failure(self, read: Read) -> str:
        grouped = self.grouped(read, lambda row: (float(row[f"{self.column}_mean"]),
                                                  float(row[f"{self.column}_std"])))  # fmt: skip
        apart = []
        for key, rows in grouped.items():
            if self.label not in rows:
                continue
            best = min(rows, key=lambda name: rows[name][0])
            (mean, std), (low, low_std) = rows[self.label], rows[best]
            if mean - low > std + low_std:
                apart.append(f"{best} lower in {'/'.join(key)}")
        return "; ".join(apart)


Predicate = Cell | Count | Lowest | Level


@dataclass(frozen=True)
class Rerun:
    """One command of a check. ``command`` writes into ``{out}``; ``compare``: the committed
    CSVs it regenerates (repository paths, globs allowed), found in ``{out}`` by file name;
    ``record``: its committed run record; ``given``: committed files copied into ``{out}``
    first (inputs the command reads beside its own results); ``partial``: it regenerates only
    some rows of those files (a claim's objectives), so committed rows it lacks are no
    difference."""

    command: str
    compare: tuple[str, ...]
    record: str
    given: tuple[str, ...] = ()
    partial: bool = False

    def committed(self) -> list[str]:
        """The committed files ``compare`` names, in order."""
        found = [sorted(glob.glob(pattern, root_dir=REPO)) for pattern in self.compare]
        return list(dict.fromkeys(path for paths in found for path in paths))

    def study(self) -> str | None:
        """The Push-T study the command runs (its zoo policies must be shipped), else None."""
        argv = shlex.split(self.command)
        return argv[3] if argv[1:3] == ["-m", "minipusht"] else None


@dataclass(frozen=True)
class Check:
    """A claim's check: its ``reruns``, the predicates ``holds`` of its verdict and its
    ``cost`` class; or ``why_not``, the one-line reason it has no cheap check. ``note``: what
    the check leaves out of the claim."""

    reruns: tuple[Rerun, ...] = ()
    holds: tuple[Predicate, ...] = ()
    cost: str = ""
    why_not: str = ""
    note: str = ""

    def __post_init__(self) -> None:
        if bool(self.why_not) == bool(self.reruns):
            raise ValueError("a check has reruns or a reason it has none, not both")
        if self.reruns and self.cost not in COSTS:
            raise ValueError(f"cost {self.cost!r}; valid: {', '.join(COSTS)}")

    def source(self, path: str) -> Rerun:
        """The rerun that regenerates the committed file ``path``."""
        for rerun in self.reruns:
            if path in rerun.committed():
                return rerun
        raise KeyError(f"no rerun of this check regenerates {path}")


@dataclass
class Diff:
    """How regenerated tables differ from the committed ones."""

    numbers: int = 0  # numeric cells compared
    differing: int = 0
    outcomes: int = 0  # ``OUTCOMES`` cells that changed
    first_outcome: str = ""  # file:line:column of the first
    max_rel: float = 0.0
    first: str = ""  # file:line:column of the first differing number
    problems: tuple[str, ...] = ()  # missing files, columns or rows

    def add(self, other: Diff) -> None:
        self.numbers += other.numbers
        self.differing += other.differing
        self.outcomes += other.outcomes
        self.first_outcome = self.first_outcome or other.first_outcome
        self.max_rel = max(self.max_rel, other.max_rel)
        self.first = self.first or other.first
        self.problems += other.problems

    @property
    def identical(self) -> bool:
        return self.differing == 0 and self.outcomes == 0 and not self.problems


def _rel(a: float, b: float) -> float:
    """|a - b| relative to the larger magnitude; inf when exactly one is NaN."""
    if math.isnan(a) or math.isnan(b):
        return 0.0 if math.isnan(a) and math.isnan(b) else math.inf
    scale = max(abs(a), abs(b))
    return 0.0 if scale == 0 else abs(a - b) / scale


def _keyed(rows: list[dict], columns: list[str]) -> dict[tuple, tuple[int, dict]]:
    """Each row (with its line in the file) by its text cells (``OUTCOMES`` aside) and its rank
    among rows that share them."""
    out: dict[tuple, tuple[int, dict]] = {}
    seen: dict[tuple, int] = {}
    for line, row in enumerate(rows, start=2):
        label = tuple((c, row[c]) for c in columns
                      if c not in OUTCOMES and isinstance(_value(row[c]), str))  # fmt: skip
        seen[label] = seen.get(label, -1) + 1
        out[(label, seen[label])] = (line, row)
    return out


def compare_csv(committed: Path, regenerated: Path, name: str, partial: bool = False) -> Diff:
    """The numbers and ``OUTCOMES`` of ``regenerated`` against ``committed`` (shown as
    ``name``), cell by cell: rows matched by their text cells and order, ``TIMINGS`` columns
    left out."""
    if not regenerated.exists():
        return Diff(problems=(f"{name} not written",))
    old, new = records.read_csv(committed), records.read_csv(regenerated)
    columns = lambda rows: [c for c in (rows[0] if rows else {}) if not TIMINGS.fullmatch(c)]  # noqa: E731
    shared = [c for c in columns(old) if c in columns(new)]
    diff = Diff()
    if set(columns(old)) != set(columns(new)):
        gone, extra = set(columns(old)) - set(shared), set(columns(new)) - set(shared)
        diff.problems += (f"{name}: columns {sorted(gone)} gone, {sorted(extra)} new",)
    before, after = _keyed(old, shared), _keyed(new, shared)
    unmatched = [k for k in after if k not in before]
    missing = [k for k in before if k not in after] if not partial else []
    for what, keys in (("not in the committed file", unmatched), ("not regenerated", missing)):
        if keys:
            diff.problems += (f"{name}: {len(keys)} rows {what}",)
    for key in after:
        if key not in before:
            continue
        (line, row), (_, got) = before[key], after[key]
        for c in shared:
            a, b = _value(row[c]), _value(got[c])
            if c in OUTCOMES and row[c] != got[c]:
                diff.outcomes += 1
                diff.first_outcome = diff.first_outcome or f"{name}:{line}:{c}"
            if isinstance(a, str):
                continue  # a label (part of the key) or an outcome
            diff.numbers += 1
            rel = _rel(a, b) if isinstance(b, float) else math.inf
            if row[c] != got[c] and rel > 0:
                diff.differing += 1
                diff.max_rel = max(diff.max_rel, rel)
                diff.first = diff.first or f"{name}:{line}:{c}"
    return diff


def same_machine(committed: dict | None, here: dict | None) -> bool:
    """Whether two ``records.read_machine`` records agree on every field that changes numbers
    (an unknown machine is never the same)."""
    if committed is None or here is None:
        return False
    return all(str(committed[k]) == str(here[k]) for k in records.NUMERIC_FIELDS)


def describe(machine: dict | None) -> str:
    """``AMD EPYC AVX2, 1 thread`` (``unknown`` without a record): the CPU, the kernels'
    instruction set (``records.kernel_isa``) and the torch threads."""
    if machine is None:
        return "unknown"
    threads = int(machine["torch_threads"])
    return f"{machine['cpu']} {machine['kernel_isa']}, {threads} thread{'s' * (threads > 1)}"
