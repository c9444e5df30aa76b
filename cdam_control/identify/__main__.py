"""`python -m cdam_control.identify`: the same as `cdam-identify`."""

import sys

from cdam_control.identify.cli import main

sys.exit(main())
