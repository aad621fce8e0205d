"""``python -m negfb_control``: the ``negfb`` command line, exiting with its status."""

import sys

from negfb_control.cli import main

sys.exit(main())
