"""`python -m server.cli ...` runs the `extremcontrol` command line."""

import sys

from server.cli import main

sys.exit(main())
