"""``python -m coopfg.cli``: the command line."""

import sys

from coopfg.cli.main import main

sys.exit(main())
