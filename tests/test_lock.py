"""The experiment folder's writer lock under contention: never two holders at once."""

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from grc.run import folder

HOLD = textwrap.dedent("""
    import sys, time
    from grc.run.folder import Lock
    lock = Lock(sys.argv[1]).acquire()
    print("held", flush=True)
    time.sleep(60)
""")

CONTEND = textwrap.dedent("""
    import os, sys, time
    from grc.run.folder import BusyError, Lock
    start_at = float(sys.argv[2])
    while time.time() < start_at:
        pass
    try:
        lock = Lock(sys.argv[1]).acquire()
    except BusyError:
        sys.exit(0)
    t0 = time.time()
    time.sleep(0.3)
    t1 = time.time()
    lock.release()
    with open(os.path.join(sys.argv[3], f"won-{os.getpid()}"), "w") as f:
        f.write(f"{t0} {t1}")
""")


def test_a_held_lock_refuses_even_while_its_file_is_still_empty(tmp_path):
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(tmp_path)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        (tmp_path / folder.LOCK_NAME).write_text("")  # as if read the moment the holder created it
        with pytest.raises(folder.BusyError):
            folder.Lock(tmp_path).acquire()
        assert (tmp_path / folder.LOCK_NAME).exists()
    finally:
        holder.kill()
        holder.wait()
    with folder.Lock(tmp_path):  # the kernel dropped the killed holder's lock
        assert folder.Holder.parse((tmp_path / folder.LOCK_NAME).read_text()).pid == os.getpid()


@pytest.mark.parametrize("left", ["", "stale"])
def test_contenders_for_a_free_or_stale_lock_never_hold_it_at_the_same_time(tmp_path, left):
    lock_dir, wins = tmp_path / "exp", tmp_path / "wins"
    lock_dir.mkdir()
    wins.mkdir()
    if left:
        dead = subprocess.Popen([sys.executable, "-c", "pass"])
        dead.wait()
        (lock_dir / folder.LOCK_NAME).write_text(f"{dead.pid} {os.uname().nodename}\n")
    start_at = time.time() + 1.5  # every contender imports grc first, then all try at once
    procs = [subprocess.Popen([sys.executable, "-c", CONTEND, str(lock_dir), str(start_at), str(wins)])
             for _ in range(6)]
    for p in procs:
        assert p.wait(timeout=60) == 0
    held = sorted(tuple(map(float, w.read_text().split())) for w in wins.iterdir())
    assert held, "no contender took the lock"
    for (_, end), (begin, _) in zip(held, held[1:]):
        assert begin >= end, f"two holders at once: {held}"
    assert not (lock_dir / folder.LOCK_NAME).exists()


def test_release_of_a_lock_leaves_no_file_and_a_second_lock_in_one_process_is_refused(tmp_path):
    with folder.Lock(tmp_path):
        with pytest.raises(folder.BusyError, match=f"PID {os.getpid()}"):
            folder.Lock(tmp_path).acquire()
    assert not (tmp_path / folder.LOCK_NAME).exists()
    folder.Lock(tmp_path).acquire().release()
    assert not list(Path(tmp_path).iterdir())


def test_without_flock_the_lock_is_the_file_created_exclusively(tmp_path, monkeypatch):
    import errno

    def no_locks(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(folder.fcntl, "flock", no_locks)  # a filesystem without flock
    lock = folder.Lock(tmp_path).acquire()
    assert folder.Holder.parse((tmp_path / folder.LOCK_NAME).read_text()).pid == os.getpid()
    with pytest.raises(folder.BusyError, match=f"PID {os.getpid()}"):
        folder.Lock(tmp_path).acquire()
    lock.release()
    assert not (tmp_path / folder.LOCK_NAME).exists()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (tmp_path / folder.LOCK_NAME).write_text(f"{dead.pid} {os.uname().nodename}\n")
    with folder.Lock(tmp_path):  # a dead holder's file is taken over
        assert folder.Holder.parse((tmp_path / folder.LOCK_NAME).read_text()).pid == os.getpid()
    assert not (tmp_path / folder.LOCK_NAME).exists()
