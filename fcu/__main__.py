"""`python -m fcu` runs the autopilot process."""

import sys

from fcu.cli import main

sys.exit(main())
