"""``python -m mobman_pin.cli``: the same as the ``mobman`` command."""

import sys

from mobman_pin.cli.main import main

sys.exit(main())
