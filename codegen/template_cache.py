"""Jinja's compiled templates kept between processes, in lmsel's cache.

Compiling the templates is most of the cost of rendering a firmware, and every command that
runs or exports one renders it at least once to find its build (about 0.3 s of a 1 s
``lmsel train --engine c`` here). Jinja's own FileSystemBytecodeCache reads a pickle; this
one writes a line of text (the template source's checksum, which Jinja computes, and the
SHA-256 of the code) above the marshalled code, and uses a file only if both match. Any
problem with the cache (unwritable, damaged, another Python) only means compiling again.
"""

from __future__ import annotations

import contextlib
import hashlib
import marshal
import os
import stat
import sys
import tempfile
from pathlib import Path

import jinja2

CODE_LIMIT = 1 << 26  # bytes: a template's compiled code is tens of kilobytes


class CompiledTemplates(jinja2.BytecodeCache):
    def __init__(self, folder: Path):
        # marshal's format is the interpreter's, and the code is Jinja's compiler's
        self.folder = folder / f"jinja-{jinja2.__version__}-{sys.implementation.cache_tag}"

    def _path(self, bucket: jinja2.bccache.Bucket) -> Path:
        return self.folder / f"{bucket.key}.code"

    def load_bytecode(self, bucket: jinja2.bccache.Bucket) -> None:
        path = self._path(bucket)
        try:
            # a FIFO in its place would block the read for ever, a link to /dev/zero never end
            status = os.stat(path)
            if not stat.S_ISREG(status.st_mode) or status.st_size > CODE_LIMIT:
                return
            raw = path.read_bytes()
        except OSError:  # none yet, a folder in its place, unreadable
            return
        header, _, code = raw.partition(b"\n")
        if header != _header(bucket.checksum, code):
            return
        with contextlib.suppress(EOFError, ValueError, TypeError):
            bucket.code = marshal.loads(code)

    def dump_bytecode(self, bucket: jinja2.bccache.Bucket) -> None:
        code = marshal.dumps(bucket.code)
        path = self._path(bucket)
        temporary = None
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            handle, temporary = tempfile.mkstemp(prefix=path.name, suffix=".tmp", dir=self.folder)
            with os.fdopen(handle, "wb") as file:
                file.write(_header(bucket.checksum, code) + b"\n" + code)
            os.replace(temporary, path)  # whole or not at all: another process may read it
            temporary = None
        except OSError:  # the cache cannot be written: the next process compiles again
            pass
        finally:
            if temporary is not None:
                with contextlib.suppress(OSError):
                    os.unlink(temporary)


def _header(checksum: str, code: bytes) -> bytes:
    return f"{checksum} {hashlib.sha256(code).hexdigest()}".encode("ascii")
