"""``python -m pepperlift.grid run``."""

from pepperlift.grid.cli import main

raise SystemExit(main())
