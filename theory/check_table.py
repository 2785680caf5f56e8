"""Check records shared by the two theory packages, the CLI and the tests, and their text table.

A check either *verifies* a statement (status ``pass`` when the measured error is within its
tolerance, ``FAIL`` otherwise) or *refutes* a printed statement with a counterexample (status
``false as printed`` when the counterexample really violates it, ``FAIL`` when it does not, i.e.
when our claim of falsity is itself wrong). ``python -m theory`` exits 1 on any ``FAIL``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

PASS = "pass"
FAIL = "FAIL"
FALSE_AS_PRINTED = "false as printed"
INFO = "info"


@dataclass(frozen=True)
class CheckResult:
    """One row of the table printed by ``python -m theory``.

    ``value`` is the measured figure (``metric`` says what it is: an error, a ratio, a count),
    ``tol`` the threshold it is compared with; ``detail`` carries the counterexample or numbers a
    reader needs to judge the row.
    """

    claim: str
    name: str
    statement: str
    metric: str
    value: float
    tol: float
    status: str
    detail: str = ""

    @property
    def failed(self) -> bool:
        return self.status == FAIL

    def as_row(self) -> dict[str, object]:
        return asdict(self)


def verify(
    claim: str,
    name: str,
    statement: str,
    metric: str,
    value: float,
    tol: float,
    detail: str = "",
    *,
    at_least: bool = False,
) -> CheckResult:
    """Check a statement believed true: ``value <= tol`` (or ``value >= tol`` if ``at_least``)."""
    ok = bool(value >= tol) if at_least else bool(value <= tol)
    return CheckResult(
        claim, name, statement, metric, float(value), float(tol), PASS if ok else FAIL, detail
    )


def refute(
    claim: str,
    name: str,
    statement: str,
    metric: str,
    violation: float,
    tol: float,
    detail: str,
) -> CheckResult:
    """Report a printed statement as false when its counterexample violates it by more than ``tol``.

    ``violation`` is how far the counterexample breaks the printed inequality or identity
    (positive: broken). A violation within ``tol`` means we could not show the statement false,
    which is a failure of our analysis, so the row is ``FAIL``.
    """
    ok = bool(violation > tol)
    status = FALSE_AS_PRINTED if ok else FAIL
    return CheckResult(claim, name, statement, metric, float(violation), float(tol), status, detail)


def info(
    claim: str, name: str, statement: str, metric: str, value: float, detail: str = ""
) -> CheckResult:
    """A measured figure reported for the reader (tightness, a comparison) with nothing to pass."""
    return CheckResult(claim, name, statement, metric, float(value), float("nan"), INFO, detail)


def format_table(results: list[CheckResult]) -> str:
    """Fixed-width text table: claim, check, metric, value, tolerance, status."""
    header = ("claim", "check", "metric", "value", "tol", "status")
    rows = [
        (
            r.claim,
            r.name,
            r.metric,
            f"{r.value:.3g}",
            "" if r.tol != r.tol else f"{r.tol:.3g}",
            r.status,
        )
        for r in results
    ]
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows, strict=True)]
    lines = ["  ".join(str(h).ljust(w) for h, w in zip(header, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(str(x).ljust(w) for x, w in zip(row, widths, strict=True)) for row in rows]
    return "\n".join(lines)
