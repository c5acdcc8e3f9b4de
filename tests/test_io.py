"""lmsel.io's writers: a tree of files changes all at once, or not at all."""

import errno

import pytest

from lmsel.errors import UserError
from lmsel.io import atomic_write_all


def test_a_tree_whose_last_file_fails_leaves_every_old_file(tmp_path):
    """An export filled the disk at lmsel.c after it had replaced lmsel.h: the folder held
    half the old firmware and half the new (found by a probe on a small tmpfs)."""
    old = {name: f"old {name}" for name in ("a.h", "b.c", "c.json")}
    for name, text in old.items():
        (tmp_path / name).write_text(text)

    def full(tmp):
        raise OSError(errno.ENOSPC, "No space left on device")

    items = [(tmp_path / "a.h", lambda tmp: tmp.write_text("new a")),
             (tmp_path / "b.c", lambda tmp: tmp.write_text("new b")),
             (tmp_path / "c.json", full)]  # fmt: skip
    with pytest.raises(UserError, match=r"c\.json: cannot write it \(No space left on device\)"):
        atomic_write_all(items)
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == old  # no temporary either
    atomic_write_all(items[:2])
    assert (tmp_path / "a.h").read_text() == "new a" and (tmp_path / "b.c").read_text() == "new b"


def test_a_staged_folder_moves_its_files_together_and_a_stale_one_is_no_obstacle(tmp_path):
    """A run killed with SIGKILL leaves its stage behind: the next one, even under the same
    PID, stages in a folder of its own; a failed block leaves nothing in the output."""
    import os

    import pytest

    from lmsel.io import staged_folder

    (tmp_path / f".lmsel-partial-{os.getpid()}").mkdir()  # a killed run's, same PID
    with staged_folder(tmp_path) as stage:
        (stage / "run-00.json").write_text("a")
        (stage / "run-01.json").write_text("b")
        assert not (tmp_path / "run-00.json").exists()
    assert (tmp_path / "run-00.json").read_text() == "a" and (tmp_path / "run-01.json").exists()
    with pytest.raises(KeyboardInterrupt), staged_folder(tmp_path) as stage:
        (stage / "run-02.json").write_text("c")
        raise KeyboardInterrupt
    assert not (tmp_path / "run-02.json").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        f".lmsel-partial-{os.getpid()}",
        "run-00.json",
        "run-01.json",
    ]
