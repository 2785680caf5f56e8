"""Every file the project writes goes through here: written whole under a unique temporary name
in the same folder, then renamed over the target (``os.replace``), so a reader never sees half a
file and two writers of one file never collide; a results folder is held by one run at a time;
an archive that cannot be read says which file it is and how to fix it, in one line.

    with atomic(path, "wb") as f:       # any writer: torch.save(state, f), np.savez(f, ...)
        ...
    write_text(path, text)
    save_figure(fig, path, dpi=80)
    with hold(out_dir):                 # FolderBusy if another live run holds out_dir
        ...
    arrays = read_npz(path, ("states", "actions"), fix="regenerate it with ...")
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
import zipfile
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

LOCK_NAME = ".run.lock"  # in a results folder while a run writes there (``*.lock`` is ignored)
_PARTIAL: set[str] = set()  # temporary files this process is writing now
_UMASK = os.umask(0)
os.umask(_UMASK)


@contextlib.contextmanager
def atomic(path: str | Path, mode: str = "w", **open_kwargs: Any) -> Iterator[IO]:
    """An open file that becomes ``path`` when the block ends without an exception.

    The data goes to ``.<name>.<random>.tmp`` beside ``path`` (``tempfile.mkstemp``: a name no
    other writer uses), which replaces ``path`` at the end; on any exception, Ctrl-C included,
    the temporary file is removed and ``path`` keeps its old contents. ``mode`` is ``"w"`` or
    ``"wb"``; ``open_kwargs`` go to ``open`` (e.g. ``newline=""`` for CSV)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, partial = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    _PARTIAL.add(partial)
    try:
        with os.fdopen(fd, mode, **open_kwargs) as f:
            yield f
        os.chmod(partial, 0o666 & ~_UMASK)  # mkstemp's 0600 -> what open() would have made
        os.replace(partial, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(partial)
        raise
    finally:
        _PARTIAL.discard(partial)


def write_text(path: str | Path, text: str) -> Path:
    """``path.write_text(text)``, atomically. Returns the path."""
    with atomic(path, "w") as f:
        f.write(text)
    return Path(path)


def write_bytes(path: str | Path, data: bytes) -> Path:
    """``path.write_bytes(data)``, atomically. Returns the path."""
    with atomic(path, "wb") as f:
        f.write(data)
    return Path(path)


def save_figure(fig: Any, path: str | Path, **savefig_kwargs: Any) -> Path:
    """``fig.savefig(path, **savefig_kwargs)``, atomically (format from the suffix)."""
    path = Path(path)
    with atomic(path, "wb") as f:
        fig.savefig(f, format=path.suffix.lstrip(".") or "png", **savefig_kwargs)
    return path


def remove_partial() -> None:
    """Delete the temporary files this process is writing (a worker told to stop does this
    before it exits, so that an interrupted sweep leaves no partial file)."""
    for partial in list(_PARTIAL):
        with contextlib.suppress(OSError):
            os.unlink(partial)
    _PARTIAL.clear()


class FolderBusy(RuntimeError):
    """Another live process holds the results folder (``hold``)."""


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        return True
    return True


@contextlib.contextmanager
def hold(folder: str | Path) -> Iterator[Path]:
    """Hold ``folder`` for the block: ``folder/.run.lock`` holds this process's pid under an
    exclusive ``flock``, and is removed at the end.

    Raises ``FolderBusy`` (naming the holder's pid) when a live process holds it. The lock is
    the ``flock``, which the system drops when its holder dies however it dies, so a lock file
    left by a dead process (a stale pid) is simply taken over."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            text = os.read(fd, 32).decode(errors="replace").strip()
            os.close(fd)
            alive = text.isdigit() and _pid_alive(int(text))
            holder = f"pid {text}" if alive else "a process starting up"
            raise FolderBusy(
                f"{folder} is in use by another run ({holder}, lock {path}); wait for it to "
                "finish or pass another --out"
            ) from None
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # its last holder removed it between our open and flock: try again
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield path
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
        os.close(fd)


class UnreadableFile(ValueError):
    """A file the project reads is truncated, empty, of another format or version: one line,
    ``"<path>: <reason>; <fix>"``."""

    def __init__(self, path: str | Path, reason: str, fix: str):
        super().__init__(f"{path}: {reason}; {fix}")
        self.path, self.reason, self.fix = Path(path), reason, fix


def read_npz(path: str | Path, keys: tuple[str, ...], fix: str) -> dict[str, np.ndarray]:
    """The arrays ``keys`` of the ``.npz`` at ``path``, read in full (so that a truncated
    member fails here, not later). Raises ``FileNotFoundError`` when there is no file and
    ``UnreadableFile``, one line naming the file, what is wrong and ``fix``, when it is empty,
    truncated, not an ``.npz`` or lacks one of ``keys``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file; {fix}")
    if path.stat().st_size == 0:
        raise UnreadableFile(path, "empty file", fix)
    try:
        with np.load(path, allow_pickle=False) as f:
            missing = [k for k in keys if k not in f.files]
            if missing:
                raise UnreadableFile(path, f"no array {missing[0]!r} in it", fix)
            return {k: np.asarray(f[k]) for k in keys}
    except UnreadableFile:
        raise
    except (ValueError, OSError, KeyError, EOFError, zipfile.BadZipFile, zlib.error) as error:
        reason = " ".join(str(error).split()) or type(error).__name__
        why = f"truncated or not an .npz archive ({type(error).__name__}: {reason})"
        raise UnreadableFile(path, why, fix) from None
