"""`python -m gcs` runs the ground tooling CLI."""

import sys

from gcs.cli import main

sys.exit(main())
