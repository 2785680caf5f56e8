"""The claims registry: every claim the project tests, once, and the README table built from it.

    python -m toyexp.claims            # print the claims table
    python -m toyexp.claims --write    # rewrite it in README.md (between its two markers)

One ``Claim`` per ID of the claims list (``../shared/CLAIMS.md`` beside a checkout): what the paper
says with its numbers and the task they come from, what we measured (two or three sentences; the
full tables live in the results READMEs it links), the command that measures it, the files it
writes and the verdict. It sits in ``toyexp`` because that is the package every other one builds
on; ``tests/test_claims.py`` fails when the README table and this registry disagree, or when a
command, result file or notebook named here does not exist.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

from toyexp import files

REPO = Path(__file__).resolve().parent.parent
README = REPO / "README.md"
BEGIN = "<!-- claims table: python -m toyexp.claims --write -->"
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
    from toyexp.claims_list import CLAIMS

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
        prog="python -m toyexp.claims",
        description="Print the claims table built from the registry, or rewrite it in README.md.",
    )
    parser.add_argument("--write", action="store_true", help="rewrite the table in README.md")
    args = parser.parse_args(argv)
    if args.write:
        changed = write_readme()
        print(f"{README.name}: {'claims table rewritten' if changed else 'already up to date'}")
    else:
        sys.stdout.write(table() + "\n")


if __name__ == "__main__":
    main()
