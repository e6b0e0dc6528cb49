"""The experiment folder on disk: atomic writes, the writer's lock, the options it was
started with, and the bookkeeping of unfinished and aborted logs.

Everything here is about surviving the outside world: a second ``grc run`` into the same
folder (refused by ``Lock``, which names the live writer's PID and takes over a lock
whose process is gone), a kill at any moment (every file is written under ``.part``,
fsynced and renamed, so a file is either whole or absent), a full or read-only disk
(one ``OutputError`` line, no ``.part`` left), and ``--resume`` (``Started`` records the
options so the resumed experiment is the one that was started).
"""

from __future__ import annotations

import errno
import fcntl
import functools
import json
import os
import socket
import stat
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from grc.core.errors import BusyError, OutputError, UsageError

LOCK_NAME = "grc.lock"
OPTIONS_NAME = "options.json"


def output_error(err: OSError, path: Path) -> Exception:
    """The one-line error for an ``OSError`` while writing ``path``: exit 2 when the path
    cannot be a folder (a file is in the way), exit 1 otherwise (permissions, full disk)."""
    why = err.strerror or str(err)
    if err.errno in (errno.ENOTDIR, errno.EEXIST):
        return UsageError(f"cannot write {path}: {why} (a file is in the way of the output folder)")
    return OutputError(f"cannot write {path}: {why}")


def make_dirs(path: Path) -> None:
    """``mkdir -p`` that fails with one line (``output_error``)."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise output_error(e, path) from None


def write_atomic(path: str | os.PathLike[str], data: str | bytes) -> None:
    """Write ``data`` to ``path`` whole or not at all: ``.part`` + fsync + rename.

    On any error (read-only folder, full disk) the ``.part`` file is removed and an
    ``OutputError`` (or ``UsageError`` for a path that cannot be a folder) is raised. A
    ``path`` that is a FIFO, a device or a folder (or a link to one) is refused
    (``UsageError``), never replaced by a regular file.
    """
    path = Path(path)
    if os.path.exists(path) and not path.is_file():  # a FIFO, device or folder: replacing it is not writing it
        raise UsageError(f"{path}: exists and is not a regular file; not replaced")
    make_dirs(path.parent)
    tmp = path.with_name(path.name + ".part")
    raw = data.encode("utf-8") if isinstance(data, str) else data
    try:  # never through a link left at the temporary name: the file it names is not ours
        with open(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o666), "wb") as f:
            f.write(raw)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as e:
        try:
            if not tmp.is_symlink():  # a link there was not ours (O_NOFOLLOW refused it): left as it was
                tmp.unlink()
        except OSError:
            pass
        raise output_error(e, path) from None


# ---------------------------------------------------------------- the lock


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's live process
    return True


def process_start(pid: int) -> str | None:
    """When process ``pid`` started (field 22 of ``/proc/PID/stat``, clock ticks since
    boot), or None if there is no such process or no ``/proc``.

    With the PID it names one process for good: a PID reused after a crash or reboot
    has another start time.
    """
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            stat = f.read().decode("ascii", "replace")
    except OSError:
        return None
    fields = stat.rpartition(")")[2].split()  # the command name (field 2) may hold spaces and ')'
    return fields[19] if len(fields) > 19 else None  # fields after the name start at field 3


def _is_grc(pid: int) -> bool:
    """Whether ``pid`` runs grc: its command is the ``grc`` script or ``python -m grc``;
    True when it cannot be told."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            cmdline = f.read()
    except FileNotFoundError:
        return False
    except OSError:
        return True
    return runs_grc(cmdline.split(b"\0"))


def runs_grc(argv: list[bytes]) -> bool:
    """Whether a command line runs grc. Not a substring test: a path that mentions grc
    (a venv in ``/tmp/grc-ci-...``, a checkout) is not grc.

    >>> runs_grc([b"/usr/bin/python3", b"/venv/bin/grc", b"run"]), runs_grc([b"python", b"-m", b"grc"])
    (True, True)
    >>> runs_grc([b"/tmp/grc-ci/bin/python", b"-c", b"import time"])
    False
    """
    script = any(os.path.basename(arg) == b"grc" for arg in argv[:2])
    module = any(a == b"-m" and b in (b"grc", b"grc.cli") for a, b in zip(argv, argv[1:]))
    return script or module


@dataclass(frozen=True)
class Holder:
    """Who holds a lock: ``pid``, ``host`` (``socket.gethostname()``) and ``start``, the
    process's start time (``process_start``; None in a lock written without it)."""

    pid: int
    host: str
    start: str | None = None

    @classmethod
    def me(cls) -> "Holder":
        return cls(os.getpid(), socket.gethostname(), process_start(os.getpid()))

    def line(self) -> str:
        return f"{self.pid} {self.host}" + (f" {self.start}" if self.start else "") + "\n"

    @classmethod
    def parse(cls, text: str) -> "Holder":
        """``PID HOST [START]``; ``ValueError`` for anything else."""
        parts = text.split()
        if len(parts) not in (2, 3) or int(parts[0]) <= 0:
            raise ValueError(f"not a lock line: {text[:80]!r}")
        return cls(int(parts[0]), parts[1], parts[2] if len(parts) == 3 else None)

    def gone(self) -> bool:
        """Whether this holder no longer runs (on this host only; another host's is assumed
        alive). The same PID with another start time is another process (PID reuse);
        a lock without a start time (older grc) is trusted only while its PID runs grc."""
        if self.host != socket.gethostname():
            return False
        if not _alive(self.pid):
            return True
        start = process_start(self.pid)
        if start is None:  # no /proc: the PID is all there is to go by
            return False
        if self.start is not None:
            return start != self.start
        return not _is_grc(self.pid)


class Lock:
    """An exclusive writer's lock on a folder: ``<folder>/grc.lock``. Use as a context
    manager.

    The lock is the kernel's ``flock`` on that file. The kernel drops it when its holder
    dies, however it dies, and two writers can never both take it: there is no window
    between looking at the lock and taking it. The file's text, ``PID HOST START``
    (``Holder``), names the holder in the refusal (``BusyError``). A file left by a
    writer that does not ``flock`` (an older grc) still counts while its holder runs
    (``Holder.gone``: same PID and start time); it is judged under the ``flock``, so two
    writers cannot both take it over. On a filesystem without ``flock`` (some network and
    FUSE mounts) the lock is the file itself, created exclusively, and a left-over one is
    judged the same way.
    """

    def __init__(self, folder: Path):
        self.path = Path(folder) / LOCK_NAME
        self.held = False
        self._fd: int | None = None

    def _owner(self) -> Holder | None:
        try:
            return Holder.parse(self.path.read_text())
        except (OSError, ValueError, UnicodeDecodeError):
            return None

    def _busy(self, holder: Holder | None) -> BusyError:
        if holder is None:
            return BusyError(f"{self.path.parent} is being written by another grc process; wait for it to finish")
        where = "" if holder.host == socket.gethostname() else f" on {holder.host}"
        return BusyError(f"{self.path.parent} is being written by grc PID {holder.pid}{where}; wait for it to "
                         f"finish (or remove {self.path} if that process is gone)")

    def _not_a_lock(self, why: str) -> UsageError:
        return UsageError(f"{self.path} {why}; not used as the lock, nothing written (remove it if it is not "
                          "yours)")

    def acquire(self) -> "Lock":
        for _ in range(5):
            try:  # never through a link: the file at the end of one is not ours to truncate
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
            except OSError as e:
                if e.errno == errno.ELOOP:
                    raise self._not_a_lock("is a symbolic link") from None
                raise output_error(e, self.path) from None
            info = os.fstat(fd)  # 0 links is a lock just released (unlinked): taken again below
            if not stat.S_ISREG(info.st_mode) or info.st_nlink > 1:
                os.close(fd)
                raise self._not_a_lock("is not a plain file" if not stat.S_ISREG(info.st_mode)
                                       else "is a hard link to another file")
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                raise self._busy(self._owner()) from None
            except OSError:  # no flock on this filesystem
                os.close(fd)
                return self._acquire_exclusive()
            try:
                if os.fstat(fd).st_ino != os.stat(self.path).st_ino:
                    raise FileNotFoundError  # released (unlinked) between our open and our flock
                left = _read_holder(fd)
                if left is not None and left.pid != os.getpid() and not left.gone():
                    raise self._busy(left)  # a live writer that does not flock
                os.ftruncate(fd, 0)
                os.pwrite(fd, Holder.me().line().encode(), 0)
            except FileNotFoundError:
                os.close(fd)
                continue
            except BusyError:
                os.close(fd)
                raise
            except OSError as e:
                os.close(fd)
                raise output_error(e, self.path) from None
            self._fd, self.held = fd, True
            return self
        raise BusyError(f"{self.path}: could not take the lock (contended)")

    def _acquire_exclusive(self) -> "Lock":
        """The lock without ``flock``: the file created exclusively, with its text."""
        me = Holder.me().line()
        for _ in range(5):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                holder = self._owner()
                if holder is not None and not holder.gone():
                    raise self._busy(holder) from None
                try:  # stale (its process is gone or is another one) or unreadable half-written: take it over
                    self.path.unlink()
                except FileNotFoundError:
                    pass
                continue
            except OSError as e:
                raise output_error(e, self.path) from None
            try:
                os.write(fd, me.encode())
            finally:
                os.close(fd)
            self.held = True
            return self
        raise BusyError(f"{self.path}: could not take the lock (contended)")

    def release(self) -> None:
        if self._fd is not None:  # unlinked while still held, so no one takes a file about to vanish
            try:
                if os.fstat(self._fd).st_ino == os.stat(self.path).st_ino:
                    self.path.unlink()
            except OSError:
                pass
            os.close(self._fd)
            self._fd = None
        elif self.held:
            owner = self._owner()
            if owner is not None and owner.pid == os.getpid():
                try:
                    self.path.unlink()
                except OSError:
                    pass
        self.held = False

    def __enter__(self) -> "Lock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _read_holder(fd: int) -> Holder | None:
    """The holder a lock file names, or None for an empty or unreadable one."""
    try:
        return Holder.parse(os.pread(fd, 4096, 0).decode("utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None


# ---------------------------------------------------------------- the options it was started with


@dataclass(frozen=True)
class Started:
    """What an experiment folder was started with; ``--resume`` runs exactly this again."""

    runs: int
    controllers: tuple[str, ...]
    seed: int
    camera_every: int
    timeout: float | None
    backend: str
    backend_options: dict[str, Any] = field(default_factory=dict)

    def save(self, folder: Path) -> None:
        write_atomic(Path(folder) / OPTIONS_NAME, json.dumps(asdict(self), indent=1))

    @classmethod
    def load(cls, folder: Path) -> "Started | None":
        """The recorded options, or None for a folder without a record. A record that
        exists but cannot be read is refused (``UsageError``): guessing the options
        would resume a different experiment and report success."""
        from grc.core.errors import UsageError

        path = Path(folder) / OPTIONS_NAME
        if not path.exists():
            return None
        try:
            if not path.is_file() or path.stat().st_size > 1 << 20:
                raise ValueError("not a small regular file")
            data = json.loads(path.read_text())
            started = cls(**{**data, "controllers": tuple(data["controllers"])})
            if not (isinstance(started.runs, int) and started.runs >= 1 and started.controllers
                    and all(isinstance(c, str) for c in started.controllers)):
                raise ValueError("runs or controllers out of range")
            return started
        except (OSError, ValueError, TypeError, KeyError, RecursionError) as e:
            raise UsageError(f"{path}: the record of how this experiment was started is damaged ({e}); "
                             "fix or remove it, then rerun with the options you want") from None


# ---------------------------------------------------------------- unfinished and aborted logs


def log_status(path: Path) -> str:
    """``complete``, ``aborted`` (a finished log whose execution failed) or ``missing``
    (absent, unfinished or unreadable).

    A log counts only if it reads back whole (``grc.logs.reader.read_whole``: every
    chunk, camera frames included, with its CRC): a flipped byte in a late image chunk
    leaves the summary readable, and such a log must run again, not be kept as done.
    The answer is cached per file version (inode, size, mtime): ``--resume`` asks about
    every log several times, and reading them whole is the slow part.
    """
    try:
        info = path.stat()
    except OSError:
        return "missing"
    if not path.is_file():
        return "missing"
    return _status_of(str(path), info.st_ino, info.st_size, info.st_mtime_ns)


@functools.lru_cache(maxsize=4096)
def _status_of(path: str, ino: int, size: int, mtime_ns: int) -> str:
    from grc.core.errors import LogError
    from grc.logs.reader import read_whole

    try:
        summary = read_whole(path).summary
    except LogError:
        return "missing"
    if summary is None:
        return "missing"
    return "complete" if summary.get("status") == "complete" else "aborted"


def aborted_name(path: Path, k: int, kind: str = "aborted") -> Path:
    """Where the ``k``-th aborted (or damaged) attempt of ``path`` is kept:
    ``aborted-run-003-1.mcap`` (outside the ``run-*.mcap`` pattern, so readers and
    reports do not count it)."""
    return path.with_name(f"{kind}-{path.stem}-{k}{path.suffix}")


def keep_aborted(path: Path, kind: str = "aborted") -> Path:
    """Move an aborted log aside (for the record) so the execution can run again;
    ``kind="damaged"`` for a final-named log that cannot be read (``grc logs recover``
    may still rebuild it: it is never overwritten)."""
    k = 1
    while aborted_name(path, k, kind).exists():
        k += 1
    target = aborted_name(path, k, kind)
    try:
        os.replace(path, target)
    except OSError as e:
        raise output_error(e, target) from None
    return target


def discard_partial(folder: Path) -> list[Path]:
    """Move ``.part`` logs left by an interrupted or killed run out of the way, as
    ``interrupted-run-NNN-K.mcap.part`` (never deleted: ``grc logs recover`` reads them);
    their executions run again."""
    kept = []
    for p in Path(folder).glob("*/run-*.mcap.part"):
        k = 1
        while (target := p.with_name(f"interrupted-{p.name[:-len('.mcap.part')]}-{k}.mcap.part")).exists():
            k += 1
        try:
            os.replace(p, target)
            kept.append(target)
        except OSError:
            pass
    return kept
