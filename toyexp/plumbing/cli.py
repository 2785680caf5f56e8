"""What every command line of the project shares: the argument types of counts, seeds and
``--jobs`` (one message for a bad value everywhere), and ``guard``, the top level that turns
Ctrl-C, SIGTERM and a busy results folder into one line and an exit code.

    parser.add_argument("--jobs", type=cli.JOBS, default=2)
    parser.add_argument("--seeds", type=cli.SEED, nargs="+", default=[0])
    sys.exit(cli.guard(main))
    cli.add_dataclass_options(parser, OptimConfig)   # one flag per field, from its metadata
"""

from __future__ import annotations

import argparse
import dataclasses
import signal
import sys
import threading
from collections.abc import Callable
from typing import Any

from toyexp.plumbing import files, sweep


def count(low: int) -> Callable[[str], int]:
    """An argparse ``type``: an integer >= ``low``, else exit 2 with
    ``argument --x: expected an integer >= low, got '...'``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < low:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {text!r}")
        return value

    parse.__name__ = f"integer >= {low}"  # what argparse names the type in its messages
    return parse


JOBS = count(1)  # --jobs: worker processes
SEED = count(0)  # --seed, --seeds: numpy and torch take seeds >= 0


def guard(main: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """``main(*args, **kwargs)`` with SIGINT and SIGTERM raised as ``sweep.Interrupted``
    (which also stops the workers of a running sweep at once).

    On an interruption: stop every worker left, print ``interrupted; N of M done, rerun the same
    command to resume`` and exit 130 (SIGINT) or 143 (SIGTERM). A results folder another live
    run holds (``files.FolderBusy``): one line, exit 2. Anything else propagates."""
    handlers = {}
    if threading.current_thread() is threading.main_thread():
        handlers = {s: signal.signal(s, sweep.on_signal) for s in sweep.SIGNALS}
    try:
        return main(*args, **kwargs)
    except KeyboardInterrupt as error:  # sweep.Interrupted, or Ctrl-C before the handler
        for s in handlers:
            signal.signal(s, signal.SIG_IGN)  # a second Ctrl-C does not break the clean-up
        sweep.stop_all()
        if not isinstance(error, sweep.Interrupted):
            error = sweep.Interrupted(signal.SIGINT)
        print(error, file=sys.stderr, flush=True)
        raise SystemExit(128 + error.signum) from None
    except files.FolderBusy as error:
        print(f"error: {error}", file=sys.stderr, flush=True)
        raise SystemExit(2) from None
    finally:
        for s, handler in handlers.items():
            signal.signal(s, handler)


def _flag_type(f: dataclasses.Field) -> Callable[[str], Any]:
    """The argparse ``type`` of a dataclass field: its metadata's ``type``, else its default's
    (a bool reads ``1``/``true``/``yes`` as True)."""
    kind = f.metadata.get("type") or type(f.default)
    if kind is bool:
        return lambda text: text.lower() in ("1", "true", "yes")
    if kind is type(None):
        raise TypeError(f"field {f.name} defaults to None: give its type in the metadata")
    return kind


def add_dataclass_options(parser: argparse.ArgumentParser, cls) -> None:
    """One ``--field-name`` per field of the dataclass ``cls``, its type, choices and help from
    the field's metadata (``toyexp.gcp.train.option``), default None (not given), so that a
    preset or the dataclass's own default applies: ``dataclass_values`` reads them back."""
    for f in dataclasses.fields(cls):
        meta = f.metadata
        parser.add_argument(
            f"--{f.name.replace('_', '-')}",
            dest=f.name,
            type=_flag_type(f),
            choices=meta.get("choices"),
            default=None,
            help=f"{meta.get('help') or f.name.replace('_', ' ')} (default: {f.default})",
        )


def dataclass_values(args: argparse.Namespace, cls) -> dict:
    """The fields of ``cls`` given on the command line (``add_dataclass_options``)."""
    given = {f.name: getattr(args, f.name, None) for f in dataclasses.fields(cls)}
    return {name: value for name, value in given.items() if value is not None}
