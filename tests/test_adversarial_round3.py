"""Round 3 of the adversarial tests: hostile paths, devices, kills and damage against
this round's new mechanisms (the flock writer lock, report/plan --force, --resume's
whole-log check)."""

import os
import stat

import pytest
from click.testing import CliRunner

from grc.cli.main import main
from grc.core.errors import GrcError
from grc.run import folder


# ---------------------------------------------------------------- the writer lock


@pytest.mark.parametrize("link", ["symlink", "dangling", "hardlink"])
def test_a_lock_file_that_links_to_a_users_file_never_writes_that_file(tmp_path, link):
    """grc.lock as a symlink (or hard link) to a user's file: the lock opened it through
    the link and truncated the user's file to 'PID HOST START'."""
    exp = tmp_path / "exp"
    exp.mkdir()
    precious = tmp_path / "precious.txt"
    if link != "dangling":
        precious.write_text("my notes\n")
    if link == "hardlink":
        os.link(precious, exp / folder.LOCK_NAME)
    else:
        os.symlink(precious, exp / folder.LOCK_NAME)
    with pytest.raises(GrcError) as err:
        folder.Lock(exp).acquire()
    assert folder.LOCK_NAME in str(err.value) and err.value.exit_code == 2
    if link == "dangling":
        assert not precious.exists()  # not created through the link
    else:
        assert precious.read_text() == "my notes\n"


# ---------------------------------------------------------------- --out FILE --force onto what is not a file


def _fifo(path):
    os.mkfifo(path)
    return path


def test_write_atomic_never_replaces_a_fifo_or_device_even_when_forced(tmp_path):
    """``grc plan --out /dev/stdout --force`` (or any device / FIFO) replaced the node
    itself with a regular file (as root: /dev/null gone for everyone)."""
    node = _fifo(tmp_path / "pipe")
    with pytest.raises(GrcError) as err:
        folder.write_atomic(node, "{}")
    assert err.value.exit_code == 2 and "pipe" in str(err.value)
    assert stat.S_ISFIFO(os.lstat(node).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe"]


def test_plan_out_and_png_forced_onto_a_fifo_refuse_and_keep_it(tmp_path):
    for flag in ("--out", "--png"):
        node = _fifo(tmp_path / f"pipe{flag}")
        r = CliRunner().invoke(main, ["plan", "quick", flag, str(node), "--force"])
        assert r.exit_code == 2, r.output
        assert "Traceback" not in r.output and len(r.output.strip().splitlines()) == 1
        assert stat.S_ISFIFO(os.lstat(node).st_mode)


def test_plan_png_with_an_unknown_format_is_bad_input_before_anything_is_written(tmp_path):
    """``grc plan --png p.bogus --out p.json``: a matplotlib ValueError traceback (exit 1),
    after p.json had been written."""
    r = CliRunner().invoke(main, ["plan", "quick", "--out", str(tmp_path / "p.json"),
                                  "--png", str(tmp_path / "p.bogus")])
    assert r.exit_code == 2, r.output
    assert "--png" in r.output and len(r.output.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_plan_png_on_a_full_disk_is_one_line_and_leaves_nothing(tmp_path, monkeypatch):
    """A full disk (ENOSPC from savefig) was a PIL traceback."""
    import errno

    from matplotlib.figure import Figure

    def full(self, fname, *a, **k):
        open(fname, "wb").close()  # as a real full disk does: the file exists, then the write fails
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Figure, "savefig", full)
    r = CliRunner().invoke(main, ["plan", "quick", "--png", str(tmp_path / "p.png")])
    assert r.exit_code == 1, r.output
    assert "Traceback" not in r.output and "No space left" in r.output.strip().splitlines()[-1]
    assert list(tmp_path.iterdir()) == []
