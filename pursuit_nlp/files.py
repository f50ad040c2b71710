"""The one writer of files and output folders: whole or not at all.

Everything pursuit-nlp writes goes through here.  :func:`write_file` writes one file
through a temporary sibling that is renamed into place; :func:`staged_folder` stages a
run's outputs in a hidden folder next to the output folder and moves them in at the end.
A failure or an interrupt leaves the old files or none, never half a file, and nothing
staged behind; what a run killed outright (``kill -9``) staged is swept by the next run
that writes into the same folder.  One permission rule: a file gets the mode of the file it replaces, else
that of a normally created file (``0666`` less the umask); a folder ``0777`` less the umask.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import stat
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, BinaryIO

from .console import SIGNALS

__all__ = ["file_mode", "folder_mode", "staged_folder", "write_file"]


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def file_mode(path: str | os.PathLike[str]) -> int:
    """Permission bits for a file written at ``path``: its current ones, else ``0666`` less the umask."""
    try:
        return stat.S_IMODE(Path(path).stat().st_mode)
    except OSError:
        return 0o666 & ~_umask()


def folder_mode() -> int:
    """Permission bits of a folder pursuit-nlp creates: ``0777`` less the umask."""
    return 0o777 & ~_umask()


def write_file(path: str | os.PathLike[str], write: Callable[[BinaryIO], Any]) -> Path:
    """Write ``path`` atomically: ``write(f)`` fills a temporary sibling, which is then
    synced and renamed into place.

    Raises
    ------
    FileNotFoundError
        When the folder of ``path`` does not exist (the message names ``path``).
    """
    target = Path(path)
    if target.parent.is_dir():
        _sweep(target.parent, ".part")
    try:
        fd, tmp = tempfile.mkstemp(prefix=_stage_prefix(target), suffix=".part", dir=target.parent)
    except FileNotFoundError:
        raise FileNotFoundError(2, "no such folder", str(target)) from None
    try:
        os.chmod(tmp, file_mode(target))  # mkstemp makes it 0600
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target


def _stage_prefix(target: Path) -> str:
    """``.<name>.<pid>.``: what a staged file or folder of ``target`` is named after, so that
    the ones a killed run (``kill -9``) left behind can be told from those of a live run."""
    return f".{target.name}.{os.getpid()}."


_STAGED = re.compile(r"^\..+\.(\d+)\.[A-Za-z0-9_]{8}(\.part|\.tmp)$")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # somebody else's process
        return True
    return True


def _sweep(folder: Path, suffix: str) -> None:
    """Remove what killed runs staged in ``folder`` (their process is gone)."""
    try:
        entries = list(folder.iterdir())
    except OSError:
        return
    for entry in entries:
        found = _STAGED.match(entry.name)
        if found and found.group(2) == suffix and not _alive(int(found.group(1))):
            with contextlib.suppress(OSError):
                if entry.is_dir() and not entry.is_symlink():
                    shutil.rmtree(entry)
                else:
                    entry.unlink()


@contextlib.contextmanager
def _signals_ignored() -> Iterator[None]:
    """The stopping signals ignored for the block (only possible in the main thread): the
    few renames of a commit are not cut in half."""
    try:
        old = {s: signal.signal(s, signal.SIG_IGN) for s in SIGNALS}
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _make_parents(folder: Path) -> list[Path]:
    """Create the missing ancestors of ``folder``; the ones created, outermost first."""
    created = []
    for d in reversed([folder.parent, *folder.parent.parents]):
        if not d.exists():
            d.mkdir()
            created.append(d)
    return created


def _commit(tmp: Path, outdir: Path, managed: Iterable[str]) -> list[str]:
    """Move the staged outputs into ``outdir``; names of ``managed`` that this run did not
    write are removed (they belong to an earlier run).  Returns the names moved in."""
    names = sorted(p.name for p in tmp.iterdir())
    with _signals_ignored():
        if not outdir.exists():
            os.chmod(tmp, folder_mode())
            os.rename(tmp, outdir)  # one atomic step
            return names
        for name in names:
            dest = outdir / name
            if dest.is_dir() and not dest.is_symlink():
                shutil.rmtree(dest)
            os.replace(tmp / name, dest)
        for stale in set(managed) - set(names):
            stale_path = outdir / stale
            if stale_path.is_dir() and not stale_path.is_symlink():
                shutil.rmtree(stale_path)
            else:
                stale_path.unlink(missing_ok=True)
        tmp.rmdir()
    return names


@contextlib.contextmanager
def staged_folder(outdir: str | os.PathLike[str], managed: Iterable[str] = ()) -> Iterator[Path]:
    """Stage a run's outputs and move them into ``outdir`` when the block ends cleanly.

    Yields a hidden folder next to ``outdir`` to write into.  On a clean exit its
    contents replace those of ``outdir`` (a new ``outdir`` appears in one rename); on an
    exception (or Ctrl-C) the staging folder and any parent folders created for it are
    removed, and ``outdir`` is as it was.  ``managed``: the names this kind of run writes
    into ``outdir``, so that those an earlier run left and this one does not make are
    removed.
    """
    out = Path(outdir)
    created = _make_parents(out)
    _sweep(out.parent, ".tmp")
    try:
        tmp = Path(tempfile.mkdtemp(prefix=_stage_prefix(out), suffix=".tmp", dir=out.parent))
    except BaseException:
        _remove_folders(created)
        raise
    try:
        yield tmp
        _commit(tmp, out, managed)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        _remove_folders(created)
        raise


def _remove_folders(created: list[Path]) -> None:
    for d in reversed(created):
        with contextlib.suppress(OSError):
            d.rmdir()
