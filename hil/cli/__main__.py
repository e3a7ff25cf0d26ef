"""``python -m hil.cli``: the ``pvfc-hil`` command line."""

import sys

from hil.cli.main import main

sys.exit(main())
