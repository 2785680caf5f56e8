"""``python -m theory``: run every check of claims E2, R1, R2, print the table, write CSVs and PNGs.

Results go to ``outputs/theory/`` (not tracked) unless ``--out`` says otherwise; the committed
results in ``theory/results/`` change only through an explicit ``--out theory/results``. Every run
writes ``run.txt`` beside its results: the command, the seed, the git commit and the wall time.

Exit code 0 when every check of a correct (or corrected) statement passes, 1 otherwise. Rows with
status "false as printed" are statements of the paper shown false by a counterexample; they are
findings, not failures.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import asdict, is_dataclass
from pathlib import Path

import numpy as np

from toyexp.plumbing import cli, files
from toyexp.plumbing.records import write_csv, write_run_txt

PARTS = ("all", "ridge", "lipschitz")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m theory",
        description=(
            "Verify the paper's theory numerically: the ridge surrogate of MIP (claims R1, R2; "
            "sympy + Monte Carlo) and the sqrt(1+1/kappa) Lipschitz bound of the flow map (claim "
            "E2; Gaussian and mixture targets). Prints one row per check and writes CSV + PNG "
            "results. Exit code 1 if a check of a correct statement fails."
        ),
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("outputs/theory"),
        help="output directory (default: %(default)s; the committed results: theory/results)",
    )
    parser.add_argument(
        "--seed", type=cli.SEED, default=0, help="seed of every random draw (default: %(default)s)"
    )
    parser.add_argument(
        "--part", choices=PARTS, default="all", help="which checks to run (default: %(default)s)"
    )
    parser.add_argument(
        "--quick", action="store_true", help="the small sizes used by tests/test_theory.py"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    return parser.parse_args(argv)


def as_rows(items: list[object]) -> list[dict]:
    """Dicts or dataclass instances as dict rows for ``records.write_csv``."""
    return [asdict(r) if is_dataclass(r) else dict(r) for r in items]


def column_rows(columns: dict[str, np.ndarray]) -> list[dict]:
    """Equal-length 1-D arrays as dict rows, one per index, for ``records.write_csv``."""
    keys = list(columns)
    values = zip(*(np.asarray(columns[k]).tolist() for k in keys), strict=True)
    return [dict(zip(keys, row, strict=True)) for row in values]


def main(argv: list[str] | None = None) -> int:
    """Parse, then run every check holding ``--out`` (one run per results folder)."""
    wall_start = time.perf_counter()
    args = parse_args(argv)
    return cli.guard(_locked, args, argv, wall_start)


def _locked(args: argparse.Namespace, argv: list[str] | None, wall_start: float) -> int:
    with files.hold(args.out):
        return _run(args, argv, wall_start)


def _run(args: argparse.Namespace, argv: list[str] | None, wall_start: float) -> int:
    # Heavy imports after argument parsing, so that --help and bad input answer at once.
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from theory import lipschitz_bound, plots, ridge_surrogate
    from theory.check_table import CheckResult, format_table

    def save(fig: plt.Figure, path: Path) -> None:
        files.save_figure(fig, path, dpi=100)
        plt.close(fig)

    args.out.mkdir(parents=True, exist_ok=True)
    progress = not args.quiet
    if args.quick:
        args.out = args.out / "quick"
        args.out.mkdir(parents=True, exist_ok=True)
    # Independent streams per part, so that --part ridge/lipschitz reproduce the rows of --part all.
    ridge_rng, lip_rng = (
        np.random.default_rng(s) for s in np.random.SeedSequence(args.seed).spawn(2)
    )
    start = time.perf_counter()
    results: list[CheckResult] = []
    if args.part in ("all", "ridge"):
        cfg = ridge_surrogate.QUICK if args.quick else ridge_surrogate.RidgeConfig()
        ridge_results, ridge_data = ridge_surrogate.run_checks(ridge_rng, cfg, progress)
        results += ridge_results
        write_csv(args.out / "ridge_monte_carlo.csv", as_rows(ridge_data["monte_carlo"]))
        write_csv(args.out / "ridge_shrink_factor.csv", column_rows(ridge_data["shrink_curves"]))
        save(
            plots.shrink_factor(ridge_data["shrink_curves"], ridge_data["shrink_params"]),
            args.out / "ridge_shrink_factor.png",
        )
        save(plots.off_subspace(ridge_data["off_subspace"]), args.out / "ridge_off_subspace.png")
        save(plots.monte_carlo(ridge_data["monte_carlo"]), args.out / "ridge_monte_carlo.png")
    if args.part in ("all", "lipschitz"):
        cfg = lipschitz_bound.QUICK if args.quick else lipschitz_bound.LipschitzConfig()
        lip_results, lip_data = lipschitz_bound.run_checks(lip_rng, cfg, progress)
        results += lip_results
        write_csv(args.out / "lipschitz_tightness.csv", as_rows(lip_data["tightness"]))
        write_csv(
            args.out / "lipschitz_scalar_asymptotics.csv",
            column_rows(lip_data["scalar_asymptotics"]),
        )
        write_csv(args.out / "lipschitz_mixture.csv", as_rows(lip_data["mixture"]))
        bim = lip_data["bimodal"]
        write_csv(
            args.out / "lipschitz_bimodal.csv",
            column_rows({k: bim[k] for k in ("z", "dphi_do", "int_e", "ratio")}),
        )
        save(
            plots.tightness(lip_data["tightness"], lip_data["scalar_asymptotics"]),
            args.out / "lipschitz_tightness.png",
        )
        save(
            plots.contractivity(lip_data["contractivity"]), args.out / "lipschitz_contractivity.png"
        )
        save(plots.bimodal(bim), args.out / "lipschitz_bimodal.png")
    write_csv(args.out / "checks.csv", [r.as_row() for r in results])
    elapsed = time.perf_counter() - start
    print(format_table(results))
    n_fail = sum(r.failed for r in results)
    n_false = sum(r.status == "false as printed" for r in results)
    summary = f"{len(results)} checks: {n_fail} failed, {n_false} printed statements shown false"
    argv_used = sys.argv[1:] if argv is None else argv
    write_run_txt(
        args.out,
        ["python", "-m", "theory", *argv_used],
        f"seed {args.seed}",
        f"wall time {time.perf_counter() - wall_start:.0f} s",
        summary,
    )
    print(
        f"\n{len(results)} checks in {elapsed:.0f} s: {n_fail} failed, {n_false} printed "
        f"statements shown false (counterexamples in the detail column of the checks CSV)."
    )
    for r in results:
        if r.status in ("false as printed", "FAIL"):
            print(f"  [{r.status}] {r.name}: {r.detail}")
    return 1 if n_fail else 0


if __name__ == "__main__":
    sys.exit(main())
