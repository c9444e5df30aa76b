"""`python -m cdam_control.tune`: the same as `cdam-tune`."""

import sys

from cdam_control.tune.cli import main

sys.exit(main())
