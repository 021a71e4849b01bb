"""`python -m server.cli ...` runs the `extremcontrol` command line."""

import sys

from server.cli.main import main

sys.exit(main())
