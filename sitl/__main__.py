"""``python -m sitl`` is ``apf-sitl``."""

import sys

from sitl.cli import main

sys.exit(main())
