"""The claims registry: every claim the project tests, once, and the README table built from it.

    python -m toyexp.plumbing.claims                # print the claims table
    python -m toyexp.plumbing.claims --write        # rewrite it in README.md (between its markers)
    python -m toyexp.plumbing.claims --check [IDS]  # rerun claims' cheap parts, compare numbers
    python -m toyexp.plumbing.claims --list-checks  # each claim's check command, its cost class

One ``Claim`` per ID of the claims list (``../shared/CLAIMS.md`` beside a checkout): what the paper
says with its numbers and the task they come from, what we measured (two or three sentences; the
full tables live in the results READMEs it links), the command that measures it, the files it
writes and the verdict; the rows are in ``claims_list``. ``tests/test_claims.py`` fails when the
README table and this registry disagree, or when a command, result file or notebook named here
does not exist.

Each claim also declares its reproduction check (``toyexp.plumbing.checks_list``: the cheap
commands that regenerate its numbers, the committed CSVs they regenerate, the predicates of its
verdict). ``--check`` reruns them into a temporary folder (``--out DIR`` keeps it) and prints
one line per claim: ``identical`` (the committed run record names this machine and every
number came back bit for bit), ``DIFFERS on the same machine`` (how many numbers, by how much,
where the first is), ``other machine ...: verdict holds`` or ``verdict CHANGED`` (the
committed record names another machine or none: the verdict's predicates judged on the
regenerated tables, and how far the numbers moved), or ``not checkable cheaply`` and why.
Exit 0 when every checked claim is identical or its verdict holds, 1 otherwise, 2 on an
unknown ID. ``toyexp.plumbing.claims_check`` says how.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

from toyexp.plumbing import files

REPO = Path(__file__).resolve().parents[2]
README = REPO / "README.md"
BEGIN = "<!-- claims table: python -m toyexp.plumbing.claims --write -->"
END = "<!-- end claims table -->"


@dataclass(frozen=True)
class Claim:
    """One row of the claims table. ``commands`` are shell commands (``python -m ...``);
    ``results`` and ``notebook`` are paths from the repository root; ``section`` is the link
    to the results section with the full numbers."""

    id: str
    paper: str
    ours: str
    commands: tuple[str, ...]
    verdict: str
    results: tuple[str, ...] = ()
    section: str = ""
    notebook: str = ""

    def row(self) -> str:
        links = [f"[results]({self.section})"] if self.section else []
        if self.notebook:
            links.append(f"[notebook {Path(self.notebook).name[:2]}]({self.notebook})")
        ours = self.ours.rstrip(".") + (f" ({', '.join(links)})." if links else ".")
        command = "; ".join(f"`{c}`" for c in self.commands)
        cells = [self.id, self.paper, ours, command, self.verdict]
        return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"


def table(claims: list[Claim] | None = None) -> str:
    """The markdown claims table, one row per claim in registry order."""
    from toyexp.plumbing.claims_list import CLAIMS

    lines = ["| ID | paper | ours | command | verdict |", "|---|---|---|---|---|"]
    return "\n".join(lines + [c.row() for c in claims or CLAIMS])


def readme_table(text: str) -> str:
    """The table between the README's two markers."""
    if BEGIN not in text or END not in text:
        raise ValueError(f"README.md has no claims table markers ({BEGIN!r} ... {END!r})")
    return text.split(BEGIN, 1)[1].split(END, 1)[0].strip()


def write_readme(path: Path = README) -> bool:
    """Replace the README's claims table by the registry's; True when it changed."""
    text = path.read_text()
    old = readme_table(text)
    new = table()
    if old == new:
        return False
    head, rest = text.split(BEGIN, 1)
    files.write_text(path, head + BEGIN + "\n" + new + "\n" + END + rest.split(END, 1)[1])
    return True


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m toyexp.plumbing.claims",
        description="Print the claims table built from the registry, or rewrite it in README.md.",
    )
    parser.add_argument("--write", action="store_true", help="rewrite the table in README.md")
    parser.add_argument(
        "--check",
        nargs="*",
        default=None,
        metavar="ID",
        help="rerun the cheap part of these claims (none: every claim with a check) and compare "
        "with the committed numbers; exit 0 when each is identical (same machine) or its verdict "
        "holds (other machine), 1 otherwise, 2 on an unknown ID",
    )
    parser.add_argument(
        "--list-checks", action="store_true", help="print each claim's check and its cost class"
    )
    parser.add_argument(
        "--out", type=Path, default=None, help="keep --check's regenerated files here"
    )
    args = parser.parse_args(argv)
    if args.check is not None or args.list_checks:
        from toyexp.plumbing import claims_check

        if args.list_checks:
            from toyexp.plumbing.checks_list import CHECKS

            sys.stdout.write(claims_check.list_checks(CHECKS) + "\n")
            return
        sys.exit(claims_check.run_checks(args.check, args.out))
    if args.write:
        changed = write_readme()
        print(f"{README.name}: {'claims table rewritten' if changed else 'already up to date'}")
    else:
        sys.stdout.write(table() + "\n")


if __name__ == "__main__":
    main()
