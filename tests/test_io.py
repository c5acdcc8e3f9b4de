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


def test_a_staged_folder_moves_its_files_together_and_a_stale_one_is_removed(tmp_path):
    """A run killed with SIGKILL leaves its stage behind: the next one, even under the same
    PID, stages in a folder of its own and, holding the folder, removes the stale one (it
    was left for good); a failed block leaves nothing in the output."""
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
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run-00.json", "run-01.json"]


@pytest.mark.parametrize("command", ["export", "train", "compress"])
def test_a_folder_another_command_is_writing_is_refused_in_one_line(tmp_path, capsys, command):
    """Two commands writing one folder at once both succeeded over each other's files (two
    trainings: a record of one seed beside a run of the other). Each of train, compress and
    export holds its output folder while it writes it (io.folder_held); here the test holds
    it, as a second command would, and the command is refused before it writes."""
    from lmsel.cli import main
    from lmsel.io import folder_held

    out = tmp_path / "out"
    out.mkdir()
    small = ["--landmarks", "12", "--capacity", "3"]
    if command == "compress":  # a training to compress, made before the folder is held
        config = tmp_path / "t.toml"
        config.write_text("[learning]\nepisodes = 20\ncalibration_episodes = 2\n")
        assert main(["train", *small, "--runs", "2", "--quiet", "--config", str(config),
                     "--out", str(tmp_path / "tr")]) == 0  # fmt: skip
    argv = {
        "export": ["export", "--selector", "m-first", *small, "--out", str(out)],
        "train": ["train", *small, "--runs", "2", "--episodes", "10", "--quiet", "--out", str(out)],
        "compress": ["compress", str(tmp_path / "tr"), "--rollouts", "2", "--search-generations",
                     "1", "--search-episodes", "1", "--guard-episodes", "2", "--quiet", "--out",
                     str(out)],
    }[command]  # fmt: skip
    capsys.readouterr()
    with folder_held(out):
        assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "another lmsel command is writing it" in err, err
    assert list(out.iterdir()) == []
