"""The store of finished pieces: ``DIR/cache/<kind>/<key>/`` holds a piece's files and
``piece.json`` (what it is, what it read, how long it took).

A key is the SHA-256 of the piece's kind, its parameters (configs in full, seeds, counts,
engine), the keys of its inputs, the lmsel version and a fingerprint of the code that
computes pieces. So a rerun finds every finished piece; a changed parameter changes the keys
of exactly the pieces that depend on it, through the inputs' keys; a changed algorithm (any
file of the world, filter, tasks, features, selectors, learning, compression or firmware
layers, templates included) changes every key, while editing the report or the plots does not.

A piece is written into a private temporary folder and renamed into place, so an interrupted
run leaves either the whole piece or none of it. ``piece.json`` records the SHA-256 of each
file; a piece whose files no longer match (edited, truncated, deleted) is not taken for
finished, and the next run computes it again.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import stat
from functools import lru_cache
from pathlib import Path

from lmsel import __version__
from lmsel.io import finite_number

# What computes pieces. Evaluation, reproduce and cli only arrange and report them.
_CODE = (
    "angles.py",
    "config.py",
    "seeding.py",
    "features.py",
    "world",
    "slam",
    "tasks",
    "selectors",
    "learning",
    "compression",
    "exact",
    "native",
    "evaluation/evaluate.py",
    "reproduce/pieces.py",
)


# The most seconds a stored piece may say it took (115 days; the longest take hours): a
# record beyond, or negative, was edited, and the piece is computed again.
PIECE_SECONDS_LIMIT = 1e7


@lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """SHA-256 over the source (and the C templates) of everything that computes a piece."""
    import lmsel
    import lmsel.codegen

    root = Path(lmsel.__file__).parent
    files = []
    for entry in _CODE:
        path = root / entry
        files += sorted(path.rglob("*.py")) if path.is_dir() else [path]
    codegen = Path(lmsel.codegen.__file__).parent
    files += sorted(p for p in codegen.rglob("*") if p.suffix in (".py", ".j2"))
    digest = hashlib.sha256()
    for path in files:
        name = str(path.relative_to(codegen if path.is_relative_to(codegen) else root))
        digest.update(name.encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def piece_key(kind: str, params: dict, input_keys: dict[str, str]) -> str:
    identity = {
        "kind": kind,
        "params": params,
        "inputs": input_keys,
        "lmsel": __version__,
        "code": code_fingerprint(),
    }
    text = json.dumps(identity, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def _stored_bytes(path: Path) -> bytes:
    """A cache file's bytes, if it is a regular file (not a link, which lmsel never writes):
    a FIFO put in a piece's place hung the check, and a link to /dev/zero would read without
    end. OSError otherwise, which the caller takes as "not stored whole"."""
    with open(path, "rb", opener=lambda name, flags: os.open(name, flags | os.O_NOFOLLOW
                                                            | os.O_NONBLOCK)) as file:  # fmt: skip
        if not stat.S_ISREG(os.fstat(file.fileno()).st_mode):
            raise OSError(f"{path}: not a regular file")
        return file.read()


class Store:
    def __init__(self, root: Path):
        self.root = Path(root) / "cache"

    def folder(self, kind: str, key: str) -> Path:
        return self.root / kind / key

    def has(self, kind: str, key: str) -> bool:
        """Whether the piece is stored whole: its record, and files matching the record."""
        folder = self.folder(kind, key)
        try:
            meta = json.loads(_stored_bytes(folder / "piece.json"))
            recorded, seconds = meta["files"], meta["seconds"]
        except (OSError, ValueError, KeyError, TypeError):
            return False
        # the time tables add every piece's seconds: 1e308 twice would print inf
        if not finite_number(seconds) or not 0 <= seconds <= PIECE_SECONDS_LIMIT:
            return False
        try:
            if not isinstance(recorded, dict):
                return False
            present = {p.name for p in folder.iterdir() if p.name != "piece.json"}
            if set(recorded) != present:
                return False
            return all(_sha256(_stored_bytes(folder / name)) == h for name, h in recorded.items())
        except OSError:  # a file replaced by a directory, unreadable: not stored whole
            return False

    def read(self, kind: str, key: str) -> dict[str, bytes]:
        folder = self.folder(kind, key)
        return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.name != "piece.json"}

    def meta(self, kind: str, key: str) -> dict:
        return json.loads((self.folder(kind, key) / "piece.json").read_text())

    def write(self, kind: str, key: str, files: dict[str, bytes], meta: dict) -> None:
        final = self.folder(kind, key)
        if self.has(kind, key):
            return
        meta = {**meta, "files": {name: _sha256(data) for name, data in files.items()}}
        tmp = self.root / ".incoming" / f"{key}-{os.getpid()}"
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir(parents=True)
        for name, data in files.items():
            (tmp / name).write_bytes(data)
        (tmp / "piece.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
        final.parent.mkdir(parents=True, exist_ok=True)
        if final.is_symlink() or (final.exists() and not final.is_dir()):
            final.unlink()  # not a piece at all: replace it
        elif final.exists():  # a damaged piece: replace it whole
            shutil.rmtree(final)
        os.replace(tmp, final)


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()
