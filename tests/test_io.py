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
