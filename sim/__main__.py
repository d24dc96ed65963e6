"""`python -m sim` = the `sim` console script."""

from sim.cli import main

raise SystemExit(main())
