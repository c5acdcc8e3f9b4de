"""``python -m lmsel.cli``, as it worked when the command line was one module."""

from lmsel.cli import main

raise SystemExit(main())
