"""``python -m sweepengine VERB ...`` (same as the ``sweepengine`` command)."""

import sys

from sweepengine.cli import main

sys.exit(main())
