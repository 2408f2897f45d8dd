"""`python -m rilnav` runs the command-line interface."""

from rilnav.cli.main import main

raise SystemExit(main())
