"""``python -m toyexp.plumbing.claims --check [IDS]``: rerun the cheap part of each claim and
say, per claim, whether the committed numbers came back.

Each claim's ``Check`` (``toyexp.plumbing.checks_list``) names the commands that regenerate its
numbers (toy tasks at their defaults, re-evaluations of shipped Push-T checkpoints, the theory
checks), the committed CSVs they regenerate and the predicates its verdict rests on. The
reruns write into a temporary folder (``--out DIR`` keeps them there, one sub-folder per
command, with its printed output in ``log.txt``); a command two claims share runs once. Per
claim one line:

    T1  identical (9 numbers, same machine: AMD EPYC AVX2, 1 thread)
    E1  DIFFERS on the same machine: 3 of 40 numbers, max |rel| 0.0021
        (first: <file>:<line>:<column>) (verdict holds)
    P1  other machine (committed: unknown, here: AMD EPYC AVX2, 1 thread): verdict holds;
        numbers moved: 30 of 45 numbers, max |rel| 0.04 (first: ...)
    P1  other machine (...): verdict CHANGED: p1_paired.csv [objective=flow|mip,
        value=score] verdict == better now false (verdict is level)
    P4  not checkable cheaply: <why>

(each on one line).

"Same machine": the committed run record of each command (``run.txt``, ``<study>_run.txt``)
and the rerun's own agree on every field of ``records.NUMERIC_FIELDS`` (CPU model, kernel path,
threads, torch / numpy / pymunk versions); then every number must be equal, bit for bit. A
record without a machine (runs committed before records carried one) is an unknown machine:
the verdict's predicates are judged on the regenerated tables instead. Exit 0 when every
checked claim is identical (same machine) or its verdict holds (other machine), 1 otherwise
(a rerun that fails counts as a failed check), 2 on an unknown claim ID.

Whether a verdict survives another kernel path: ``ATEN_CPU_CAPABILITY=default python -m
toyexp.plumbing.claims --check T1`` reruns on torch's portable kernels, which the rerun's record
names (``cpu_capability DEFAULT``), so the claim is judged in the other-machine mode.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from tqdm.auto import tqdm

from toyexp.plumbing import checks as spec
from toyexp.plumbing import records
from toyexp.plumbing.checks import Check, Diff, Rerun, compare_csv, describe, same_machine

CODE = Path(__file__).resolve().parents[2]  # the checkout whose code the reruns run


@dataclass(frozen=True)
class Ran:
    """What became of one rerun: its folder, and why it gave no tables ('' when it did)."""

    folder: Path
    trouble: str = ""  # "not checkable cheaply: ..." or "FAILED: ..."


def argv_of(rerun: Rerun, folder: Path) -> list[str]:
    """The rerun's command line writing into ``folder``, run by this interpreter."""
    argv = shlex.split(rerun.command.format(out=folder))
    return [sys.executable, *argv[1:]] if argv[0] == "python" else argv


def _env() -> dict[str, str]:
    """This checkout's code first on the path (the reruns run what the check runs)."""
    path = os.pathsep.join(p for p in (str(CODE), os.environ.get("PYTHONPATH", "")) if p)
    return os.environ | {"PYTHONPATH": path, "MPLBACKEND": "Agg"}


def missing_policies(rerun: Rerun) -> str:
    """For a Push-T study: why its zoo policies cannot be re-evaluated without training ('' when
    every one is shipped or cached), from ``python -m minipusht zoo --list``; a listing that
    fails raises ``RuntimeError``."""
    study = rerun.study()
    if study is None:
        return ""
    argv = shlex.split(rerun.command)
    seeds = []
    for word in argv[argv.index("--seeds") + 1 :]:  # a study's rerun names its seeds (tested)
        if not word.isdigit():
            break
        seeds.append(word)
    listing = ["python", "-m", "minipusht", "zoo", "--study", study, "--list", "--seeds", *seeds]
    done = subprocess.run([sys.executable, *listing[1:]], cwd=CODE, env=_env(),
                          capture_output=True, text=True)  # fmt: skip
    if done.returncode != 0:
        error = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"`{shlex.join(listing)}` exited {done.returncode}: {error}")
    lines = done.stdout.splitlines()
    missing = [line.split(None, 1)[1] for line in lines if line.startswith("missing")]
    if not missing:
        return ""
    total = sum(line.startswith(("missing", "cached")) for line in lines)
    return (f"{len(missing)} of the {total} policies of `{study}` are neither shipped nor "
            f"cached (first: {missing[0]}); training them takes hours")  # fmt: skip


def slug(rerun: Rerun) -> str:
    """A folder name for the rerun: its module and arguments, ``{out}`` left out."""
    words = [Path(w).name for w in shlex.split(rerun.command)[1:]
             if w not in ("-m", "--out") and "{out}" not in w]  # fmt: skip
    return re.sub(r"[^\w.@]+", "-", " ".join(words)).strip("-")[:80]


def run(rerun: Rerun, folder: Path, step: str) -> Ran:
    """Run ``rerun`` into ``folder`` (after copying its ``given`` files there); its printed
    output goes to ``folder/log.txt``, its progress bars to this process's stderr."""
    try:
        why = missing_policies(rerun)
    except RuntimeError as error:
        return Ran(folder, f"FAILED: {error}")
    if why:
        return Ran(folder, f"not checkable cheaply: {why}")
    folder.mkdir(parents=True, exist_ok=True)
    for path in rerun.given:
        shutil.copyfile(spec.REPO / path, folder / Path(path).name)
    argv = argv_of(rerun, folder)
    print(f"{step} {shlex.join(['python', *argv[1:]])}", file=sys.stderr, flush=True)
    with (
        open(folder / "log.txt", "w") as log,
        subprocess.Popen(argv, cwd=CODE, env=_env(), stdout=subprocess.PIPE, text=True) as proc,
        tqdm(desc=step.split()[-1].rstrip(":"), unit=" lines", file=sys.stderr, leave=False) as bar,
    ):  # its stderr (progress bars, errors) is this process's; its printed lines counted here
        for line in proc.stdout:
            log.write(line)
            bar.update()
    if proc.returncode != 0:
        return Ran(folder, f"FAILED: `{rerun.command}` exited {proc.returncode} (its errors "
                           "are printed above, its output in log.txt under --out)")  # fmt: skip
    return Ran(folder)


def _machines(committed: dict | None, here: dict | None) -> str:
    """``committed: X, here: Y``, and the fields that differ when X and Y read the same."""
    text = f"committed: {describe(committed)}, here: {describe(here)}"
    if committed is not None and here is not None and describe(committed) == describe(here):
        fields = [f"{k} {committed[k]} / {here[k]}" for k in records.NUMERIC_FIELDS
                  if str(committed[k]) != str(here[k])]  # fmt: skip
        text += f" ({'; '.join(fields)})"
    return text


def judge(claim: str, check: Check, ran: dict[str, Ran]) -> tuple[str, bool | None]:
    """The claim's line and whether it passed (None: not checked)."""
    if check.why_not:
        return f"{claim}  not checkable cheaply: {check.why_not}", None
    troubles = [ran[r.command].trouble for r in check.reruns if ran[r.command].trouble]
    if troubles:
        checked = not troubles[0].startswith("not checkable")
        return f"{claim}  {troubles[0]}", (False if checked else None)
    machines = []  # (committed, here) per rerun
    diff = Diff()
    for r in check.reruns:
        folder = ran[r.command].folder
        here = records.read_machine(folder / Path(r.record).name) or records.machine()
        machines.append((records.read_machine(spec.REPO / r.record), here))
        for path in r.committed():
            diff.add(compare_csv(spec.REPO / path, folder / Path(path).name, path, r.partial))

    def read(path: str) -> list[dict]:
        return records.read_csv(ran[check.source(path).command].folder / Path(path).name)

    false = []
    for predicate in check.holds:
        try:
            why = predicate.failure(read)
        except (OSError, KeyError, ValueError) as error:
            why = f"not judged: {error}"
        if why:
            false.append(f"{predicate.text()} now false ({why})")
    moved = f"none of {diff.numbers} numbers"
    if diff.differing:
        moved = (f"{diff.differing} of {diff.numbers} numbers, max |rel| {diff.max_rel:.2g} "
                 f"(first: {diff.first})")  # fmt: skip
    if diff.outcomes:
        moved += f"; {diff.outcomes} verdict / status cells changed (first: {diff.first_outcome})"
    problems = f"; {'; '.join(diff.problems)}" if diff.problems else ""
    if all(same_machine(c, h) for c, h in machines):
        here = describe(machines[0][1])
        if diff.identical:
            return f"{claim}  identical ({diff.numbers} numbers, same machine: {here})", True
        verdict = "verdict CHANGED: " + "; ".join(false) if false else "verdict holds"
        return f"{claim}  DIFFERS on the same machine: {moved}{problems} ({verdict})", False
    committed, here = next((c, h) for c, h in machines if not same_machine(c, h))
    head = f"{claim}  other machine ({_machines(committed, here)}): "
    if false:
        return head + "verdict CHANGED: " + "; ".join(false), False
    return head + f"verdict holds; numbers moved: {moved}{problems}", True


def list_checks(checks: dict[str, Check]) -> str:
    """One line per claim: its cost class and commands (``OUT``: the folder they write), or
    why it has no cheap check."""
    lines = []
    for claim, check in checks.items():
        if check.why_not:
            lines.append(f"{claim}  not checkable cheaply: {check.why_not}")
            continue
        commands = "; ".join(r.command.format(out="OUT") for r in check.reruns)
        note = f" ({check.note})" if check.note else ""
        lines.append(f"{claim}  {check.cost}: {commands}{note}")
    return "\n".join(lines)


def run_checks(
    ids: list[str], out: Path | None = None, checks: dict[str, Check] | None = None
) -> int:
    """Check the claims ``ids`` (none: every claim with a check), print one line each; the
    exit code (0 passed, 1 a check failed, 2 an unknown ID)."""
    if checks is None:
        from toyexp.plumbing.checks_list import CHECKS as checks
    unknown = [i for i in ids if i not in checks]
    if unknown:
        print(f"python -m toyexp.plumbing.claims: error: unknown claim ID {unknown[0]!r} "
              f"(valid: {', '.join(checks)})", file=sys.stderr)  # fmt: skip
        return 2
    chosen = list(dict.fromkeys(ids)) or [i for i, c in checks.items() if c.reruns]
    reruns = list(dict.fromkeys(r.command for i in chosen for r in checks[i].reruns))
    passed = True
    with tempfile.TemporaryDirectory(prefix="claims-check-") as tmp:
        root = Path(out) if out is not None else Path(tmp)
        ran: dict[str, Ran] = {}
        for claim in chosen:
            for r in checks[claim].reruns:
                if r.command not in ran:
                    step = f"[{len(ran) + 1}/{len(reruns)}] {claim}:"
                    ran[r.command] = run(r, root / f"{len(ran) + 1:02d}-{slug(r)}", step)
            line, ok = judge(claim, checks[claim], ran)
            print(line, flush=True)
            passed = passed and ok is not False
    return 0 if passed else 1
