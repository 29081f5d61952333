"""`python -m tpgp` runs the `tpgp` command (for environments without the console script on PATH)."""

import sys

from tpgp.cli import main

sys.exit(main())
