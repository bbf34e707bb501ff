"""`python -m rehearse` is the `rehearse` command."""

from .cli import main

raise SystemExit(main())
