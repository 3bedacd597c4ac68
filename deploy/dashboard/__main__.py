"""``python -m trustpatrol.deploy.dashboard``: see :mod:`trustpatrol.deploy.dashboard.command`."""

from __future__ import annotations

import sys

from trustpatrol.deploy.dashboard.command import main

if __name__ == "__main__":
    sys.exit(main())
