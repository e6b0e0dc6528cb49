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
