"""``python -m negfb``: the ``negfb`` command line, exiting with its status."""

import sys

from negfb import main

sys.exit(main())
