"""``python -m lmsel``, and the ``lmsel`` console script (:func:`run`).

The command line's imports (numpy, scipy, every command's module) take most of a second, and
a Ctrl-C in them would end in a traceback; :func:`run` reports it as ``lmsel.cli.main``
reports one during a command: one line, exit status 130.
"""

import sys


def run() -> int:
    try:
        from lmsel.cli import main

        return main()
    except KeyboardInterrupt:  # before main() handles it (its imports, its parser)
        print("lmsel: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(run())
