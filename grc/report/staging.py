"""Writing a report folder whole or not at all, and never over a user's files unasked.

A report is written into a hidden temporary folder in or beside its target
(``.<name>.<PID>.XXXX.writing``; one left by a killed writer is removed by the next
report there); only when every file is written is it moved into place: renamed as a
whole when the target does not exist yet, else file by file (``os.replace``, atomic per
file), so a failure half-way (a figure that cannot be drawn, a full disk, Ctrl-C)
leaves the target as it was. A target that already holds a file the report writes is
refused (``ReportInputError``, exit 2) unless ``replace`` is given (``--force``, or the
default ``<logdir>/report``, which grc owns and regenerates).

Two reports into one folder at once (two ``grc report --force``, or two CI jobs on the
default ``<logdir>/report``) each compute in their own stage, and the moving in is
serialized by an ``flock`` on the folder's parent (``_placing``): the second waits for
the first to finish moving (milliseconds), then checks and moves its own files, so the
folder holds one whole report, never files of both. Waiting, not refusing: both asked
for the report to be (re)written and both get what they asked; a refusal would fail a
job for nothing. Without ``--force`` the second then finds the first's report there
and is refused as it would be after it (exit 2). A holder that never lets go (a stopped
process) is waited for ``PLACE_WAIT_S``, then refused in one line (exit 2).
"""

from __future__ import annotations

import errno
import fcntl
import os
import shutil
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from grc.core.errors import OutputError, ReportInputError

STAGE_SUFFIX = ".writing"
MARKER = "index.html"  # every report writes it: its presence means "a report is there"
PLACE_WAIT_S = 60.0  # moving a report in takes milliseconds; longer is a writer that is stuck


def refuse_existing(out: str | os.PathLike[str], names: list[str] | None = None) -> None:
    """Refuse (``ReportInputError``) when ``out`` already holds a file a report would write.

    Parameters
    ----------
    out : path
        The report folder asked for.
    names : list of str, optional
        The file names the report writes (default: ``index.html``, which every report
        writes, so the check can run before anything is computed).
    """
    out = Path(out)
    if os.path.lexists(out) and not out.is_dir():
        raise ReportInputError(f"{out}: exists and is not a folder; not replaced (choose another --out)")
    clash = [n for n in (names if names is not None else [MARKER]) if os.path.lexists(out / n)]
    if clash:
        raise ReportInputError(f"{out / clash[0]}: exists; not overwritten (pass --force to replace the report "
                               "there, or --out elsewhere)")


@contextmanager
def staged_folder(out: str | os.PathLike[str], *, replace: bool) -> Iterator[Path]:
    """A temporary folder to write a report into, moved to ``out`` when the block succeeds.

    Parameters
    ----------
    out : path
        The report folder (created if needed, with its parents).
    replace : bool
        Replace files of the same name in ``out``; without it a clash is refused
        (``ReportInputError``) and nothing is moved.

    Yields
    ------
    Path
        The temporary folder (inside ``out`` if it exists, else beside it: on the same
        filesystem); removed afterwards.
    """
    out = Path(out)
    home = out if out.is_dir() else out.parent  # inside an existing folder: its parent may be read-only
    try:
        home.mkdir(parents=True, exist_ok=True)
        _remove_dead_stages(home, out.name)
        stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.{os.getpid()}.", suffix=STAGE_SUFFIX, dir=home))
    except OSError as err:
        raise _write_error(out, err, "cannot create the report folder") from None
    try:
        yield stage
        names = sorted(p.name for p in stage.iterdir())
        with _placing(out):  # the check and the move, one report at a time
            if not replace:
                refuse_existing(out, names)
            _refuse_non_files(out, names)
            _place(stage, out, names)
    except OSError as err:
        raise _write_error(out, err) from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)


@contextmanager
def _placing(out: Path, wait_s: float | None = None) -> Iterator[None]:
    """Hold the ``flock`` of ``out``'s parent folder (resolved, so two spellings of one
    folder share it) while a report is moved into ``out``. The parent, not ``out``: it
    exists before the first report (which renames its stage to ``out`` whole), and a lock
    on the folder itself leaves no file behind. Where a folder cannot be opened or
    locked (no read permission, no ``flock`` on the filesystem) the move goes on unlocked,
    as before there was a lock."""
    wait_s = PLACE_WAIT_S if wait_s is None else wait_s
    parent = os.path.dirname(os.path.realpath(out))
    try:
        fd = os.open(parent, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        yield
        return
    try:
        deadline = time.monotonic() + wait_s
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    raise ReportInputError(f"{out}: another grc report has been moving its files in for "
                                           f"{wait_s:g} s; nothing replaced (try again when it is done)") from None
                time.sleep(0.01)
            except OSError:
                break  # no flock here: unlocked, as before
        yield
    finally:
        os.close(fd)  # drops the flock


def _write_error(out: Path, err: OSError, what: str = "cannot write the report") -> Exception:
    """A path that cannot be a folder is bad input (exit 2); a full or read-only disk is
    a failure (``OutputError``, exit 1)."""
    why = err.strerror or str(err)
    if err.errno in (errno.ENOTDIR, errno.EEXIST, errno.EISDIR, errno.ENAMETOOLONG):
        return ReportInputError(f"{out}: {what}: {why}")
    return OutputError(f"{out}: {what}: {why}")


def _refuse_non_files(out: Path, names: list[str]) -> None:
    """Refuse, before anything is moved, a report name that is a folder (or a FIFO, a
    device) in ``out``: the move would fail there half-way, some files already replaced."""
    for name in names:
        target = out / name
        if os.path.lexists(target) and not target.is_symlink() and not target.is_file():
            raise ReportInputError(f"{target}: exists and is not a file; not replaced (move it away, or --out "
                                   "elsewhere)")


def _writer_gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except OSError:
        return False  # alive, someone else's
    return False


def _remove_dead_stages(home: Path, name: str) -> None:
    """Remove the stages left in ``home`` by report writers that were killed
    (``.<name>.<PID>.XXXX.writing`` whose PID no longer runs): a SIGKILL skips the
    ``finally`` that removes them, and each kill would leave one more half report."""
    prefix = f".{name}."
    try:
        entries = list(os.scandir(home))
    except OSError:
        return
    for entry in entries:
        if not (entry.name.startswith(prefix) and entry.name.endswith(STAGE_SUFFIX)):
            continue
        pid = entry.name[len(prefix):].split(".", 1)[0]
        if pid.isdigit() and entry.is_dir(follow_symlinks=False) and _writer_gone(int(pid)):
            shutil.rmtree(entry.path, ignore_errors=True)


def _place(stage: Path, out: Path, names: list[str]) -> None:
    """Move the staged files into ``out``: one rename of the folder if ``out`` is new."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(stage, 0o777 & ~umask)  # mkdtemp made it 0700
    if not os.path.lexists(out):
        try:
            os.rename(stage, out)
            return
        except OSError:
            pass  # it appeared meanwhile, or another filesystem: move file by file
    out.mkdir(parents=True, exist_ok=True)
    for name in names:
        os.replace(stage / name, out / name)
