"""``python -m authority``: start the trust authority process."""

import sys

from authority.process import main

sys.exit(main())
