"""``python -m palpation`` is the ``palpate`` command."""

import sys

from palpation.cli import main

sys.exit(main())
