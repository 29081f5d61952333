"""`python -m tpgp.reshelving record|trial ...`: one worker process of `tpgp.reshelving.workers`."""

import sys

from .workers import _worker_main

sys.exit(_worker_main())
