"""`python -m apf_companion` is the same as `apf-companion`."""

import sys

from apf_companion.cli import main

sys.exit(main())
