import sys

from negfb_control.cli import main

sys.exit(main())
