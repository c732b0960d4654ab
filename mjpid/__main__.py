"""`python -m mjpid ...`: the same as the `mjpid` command."""

import sys

from mjpid.cli import main

sys.exit(main())
