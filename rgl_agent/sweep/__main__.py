"""``python -m rgl_agent.sweep``: the ``crowdnav-sweep`` command."""

import sys

from .cli import main

sys.exit(main())
