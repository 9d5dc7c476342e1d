"""``python -m pisac_bench.cli``: the ``pisac-bench`` command."""

import sys

from pisac_bench.cli import main

sys.exit(main())
