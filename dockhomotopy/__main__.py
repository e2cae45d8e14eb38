"""`python -m dockhomotopy`: the same as the `dockhomotopy` command."""

from .cli import main

raise SystemExit(main())
