"""Result files every experiment command writes: CSV tables, their mean ± std summary over
seeds, and the ``run.txt`` record.

Shared by ``python -m toyexp`` and the ``python -m minipusht`` studies, so that a results
folder reads the same whichever command wrote it.
"""

from __future__ import annotations

import csv
import fcntl
import math
import platform
import shlex
import statistics
import subprocess
from collections.abc import Callable
from pathlib import Path

from toyexp.plumbing import files

REPO = Path(__file__).resolve().parents[2]


def write_csv(path: Path, rows: list[dict], float_format: str | None = None) -> None:
    """Dict rows to ``path`` (header: the union of keys, in first-seen order), written whole
    and then renamed (``files.atomic``: never half a file, and two writers of one file do not
    collide); floats as ``format(v, float_format)`` when given
    (e.g. ``".6g"``), else as Python prints them."""
    names = list(dict.fromkeys(k for row in rows for k in row))
    with files.atomic(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=names)
        writer.writeheader()
        for row in rows:
            if float_format is not None:
                row = {k: format(v, float_format) if isinstance(v, float) else v
                       for k, v in row.items()}  # fmt: skip
            writer.writerow(row)


def mean_std(
    rows: list[dict],
    by: tuple[str, ...],
    values: tuple[str, ...] | None = None,
    *,
    skip: tuple[str, ...] = (),
    digits: int | None = None,
) -> list[dict]:
    """The one summary over seeds: group ``rows`` by the keys ``by`` (groups in first-seen
    order); per group ``n`` and, for each key of ``values`` (default: every key of the group's
    first row outside ``by`` and ``skip``), ``<key>_mean`` and ``<key>_std``: the sample std
    (ddof 1), NaNs left out. A group with one value has no spread: its std is the row's
    ``<key>_se`` (e.g. a success rate's binomial standard error over episodes) where there is
    one, else 0. ``digits`` rounds both."""
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault(tuple(row[k] for k in by), []).append(row)
    out = []
    for key, members in groups.items():
        summary = dict(zip(by, key, strict=True)) | {"n": len(members)}
        names = values or [k for k in members[0] if k not in by and k not in skip]
        for name in names:
            x = [float(m[name]) for m in members if not math.isnan(float(m[name]))]
            mean = statistics.fmean(x) if x else math.nan
            if len(x) > 1:
                std = statistics.stdev(x)
            else:
                std = float(members[0].get(f"{name}_se", 0.0)) if len(members) == 1 else 0.0
            if digits is not None:
                mean, std = round(mean, digits), round(std, digits)
            summary[f"{name}_mean"], summary[f"{name}_std"] = mean, std
        out.append(summary)
    return out


def read_csv(path: Path) -> list[dict]:
    """The rows of a CSV file as dicts of strings."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def rewrite_csv(path: Path, change: Callable[[list[dict]], list[dict]]) -> list[dict]:
    """Replace the rows of the CSV at ``path`` (none if it does not exist) by ``change(rows)``
    under an exclusive lock on ``<path>.lock``, so that processes sharing one file take turns;
    the file is left as it is when nothing changed. Returns the new rows."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_name(path.name + ".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        rows = read_csv(path) if path.exists() else []
        new = change(rows)
        if new != rows:
            write_csv(path, new)
    return new


def git_commit() -> str:
    """The checkout's commit, marked when tracked files have uncommitted changes."""

    def git(*args: str) -> str:
        done = subprocess.run(
            ["git", *args], cwd=REPO, capture_output=True, text=True, check=True, timeout=30
        )
        return done.stdout.strip()

    try:
        sha, dirty = git("rev-parse", "HEAD"), git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return "unknown (no git checkout)"
    return sha + (" with uncommitted changes" if dirty else "")


def cpuinfo(path: str = "/proc/cpuinfo") -> dict[str, str]:
    """The first processor's fields of ``path``, Linux's ``/proc/cpuinfo`` (``{"model name":
    "AMD EPYC", "cpu family": "25", ...}``); empty without the file."""
    fields: dict[str, str] = {}
    try:
        with open(path) as f:
            for line in f:
                if not line.strip():
                    if fields:
                        break  # the end of the first processor's block
                    continue
                key, _, value = line.partition(":")
                fields.setdefault(key.strip(), value.strip())
    except OSError:
        pass
    return fields


def cpu_model() -> str:
    """The CPU's name: ``model name`` of ``/proc/cpuinfo`` (Linux), else
    ``platform.processor()``, else ``"unknown"``."""
    return cpuinfo().get("model name") or platform.processor() or "unknown"


def cpu_id(path: str = "/proc/cpuinfo") -> str:
    """The CPU's x86 ``family F model M stepping S`` (the first processor of ``path``, Linux's
    ``/proc/cpuinfo``), else ``"unknown"``.
    A virtual machine's model name can hide the generation (``AMD EPYC`` on a family 23 Zen 1
    and on an AVX-512 BF16 part alike), and the seconds a run takes differ several-fold between
    them; its numbers do not under the same kernel path, so this field is not one of
    ``NUMERIC_FIELDS``."""
    keys = {"cpu family": "family", "model": "model", "stepping": "stepping"}
    fields = cpuinfo(path)
    if any(key not in fields for key in keys):
        return "unknown"
    return " ".join(f"{name} {fields[key]}" for key, name in keys.items())


#: the environment that caps every numeric library torch calls on x86 to AVX2 kernels: torch's
#: own (ATen), oneDNN's (convolutions) and MKL's (matmuls). On an AVX-512 CPU these three
#: together reproduce an AVX2 machine's numbers bit for bit (measured on the committed P1
#: re-evaluation: ATen's cap alone left 70 of its 155 numbers different).
AVX2_KERNELS = {
    "ATEN_CPU_CAPABILITY": "avx2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "MKL_ENABLE_INSTRUCTIONS": "AVX2",
}
_ISA_ORDER = ("DEFAULT", "AVX2", "AVX512")


def _isa(name: str | None) -> str | None:
    """One of ``_ISA_ORDER`` for a name torch, oneDNN or MKL uses (``AVX512_BF16``,
    ``avx512_core``, ``AVX2_VNNI``, ``default``, ...); None for none or an unknown one."""
    name = (name or "").upper()
    for isa in reversed(_ISA_ORDER):
        if name.startswith(isa):
            return isa
    return None


def native_isa() -> str:
    """The widest of ``DEFAULT``, ``AVX2``, ``AVX512`` that this CPU's flags offer (Linux;
    elsewhere torch's own detection, which the ATen cap may lower)."""
    flags = cpuinfo().get("flags", "").split()
    if flags:
        return "AVX512" if "avx512f" in flags else "AVX2" if "avx2" in flags else "DEFAULT"
    import torch

    return _isa(torch.backends.cpu.get_cpu_capability()) or "DEFAULT"


def kernel_isa(native: str | None = None) -> str:
    """The instruction set the numeric kernels run with: the CPU's own (``native``, default
    ``native_isa()``), lowered by each library's cap (``AVX2_KERNELS`` names them). One name
    when torch, oneDNN and MKL agree (``AVX2`` on an AVX2 CPU, or on an AVX-512 CPU under all
    three caps), else each one's."""
    import os

    import torch

    native = native or native_isa()

    def capped(cap: str | None) -> str:
        return min(native, _isa(cap) or native, key=_ISA_ORDER.index)

    paths = {
        "torch": _isa(torch.backends.cpu.get_cpu_capability()) or native,
        "oneDNN": capped(
            os.environ.get("ONEDNN_MAX_CPU_ISA") or os.environ.get("DNNL_MAX_CPU_ISA")
        ),
        "MKL": capped(os.environ.get("MKL_ENABLE_INSTRUCTIONS")),
    }
    if len(set(paths.values())) == 1:
        return paths["torch"]
    return ", ".join(f"{lib} {isa}" for lib, isa in paths.items())


def machine() -> dict[str, str | int]:
    """What a float result depends on besides the code and the seeds: the CPU model (its x86
    family and model, ``cpu_id``, and the widest instruction set it offers, ``native_isa``),
    the kernel path torch dispatches to on it (``torch.backends.cpu.get_cpu_capability()``:
    the same seeded draw differs between ``AVX2`` and ``AVX512``), the instruction set every
    numeric library runs with (``kernel_isa``: torch's capability can be capped alone, and then
    oneDNN and MKL still take their AVX-512 paths), this process's torch threads (reductions
    split by thread) and the versions of python, torch, numpy and pymunk (the Push-T physics).
    Stored in every ``run.txt`` and every Push-T checkpoint."""
    from importlib import metadata

    import numpy
    import torch

    try:
        pymunk = metadata.version("pymunk")
    except metadata.PackageNotFoundError:
        pymunk = "not installed"
    native = native_isa()
    return {
        "cpu": cpu_model(),
        "cpu_id": cpu_id(),  # the generation, which sets the seconds a run takes
        "cpu_isa": native,  # what the CPU offers, whatever the caps below
        "cpu_capability": str(torch.backends.cpu.get_cpu_capability()),
        "kernel_isa": kernel_isa(native),
        "torch_threads": int(torch.get_num_threads()),
        "python": platform.python_version(),
        "torch": str(torch.__version__),  # a str subclass, which weights-only loading refuses
        "numpy": str(numpy.__version__),
        "pymunk": pymunk,
    }


# The fields of ``machine()`` that change a float result: the CPU, the instruction set of the
# numeric kernels on it, the thread count (how reductions split) and the numeric libraries'
# versions (python's own version changes no float here). A record written before ``kernel_isa``
# existed came from an uncapped machine: its ``cpu_capability`` is its kernel path.
NUMERIC_FIELDS = ("cpu", "kernel_isa", "torch_threads", "torch", "numpy", "pymunk")


def read_machine(path: Path) -> dict[str, str] | None:
    """The ``machine()`` record of the run record ``path`` (``write_run_txt``), values as
    strings; None when the file does not exist or records no machine (runs written before
    ``run.txt`` carried one): that machine is unknown."""
    path = Path(path)
    if not path.is_file():
        return None
    keys = set(machine())
    lines = path.read_text().splitlines()[1:]  # the first is the command line: "python -m ..."
    found = dict(line.split(" ", 1) for line in lines
                 if " " in line and line.split(" ", 1)[0] in keys)  # fmt: skip
    found = with_kernel_isa(found)
    return found if all(k in found for k in NUMERIC_FIELDS) else None


def with_kernel_isa(made_on: dict) -> dict:
    """A ``machine()`` record with its ``kernel_isa``: one written before that field existed
    came from an uncapped machine, so its ``cpu_capability`` is its kernel path."""
    if "kernel_isa" not in made_on and "cpu_capability" in made_on:
        return {**made_on, "kernel_isa": made_on["cpu_capability"]}
    return made_on


def write_run_txt(out_dir: Path, argv: list[str], *lines: str, name: str = "run.txt") -> Path:
    """``out_dir/name``: the command line ``argv``, the git commit, then ``lines`` (seeds,
    wall time, ...), one per line, then the ``machine()`` that ran it, one ``key value`` line
    each. Returns the path."""
    made_on = [f"{key} {value}" for key, value in machine().items()]
    text = "\n".join([shlex.join(argv), f"git commit {git_commit()}", *lines, *made_on]) + "\n"
    return files.write_text(Path(out_dir) / name, text)
