"""``python -m femld.cli``: the ``femld`` command."""

import sys

from . import main

sys.exit(main())
