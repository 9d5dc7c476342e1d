"""``python -m pisac_bench``: the ``pisac-bench`` command (:mod:`pisac_bench.cli`)."""

import sys

from pisac_bench.cli import main

sys.exit(main())
