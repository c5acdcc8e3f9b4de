from lmsel.cli import main

raise SystemExit(main())
