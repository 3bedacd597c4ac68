"""``python -m trustpatrol.authority``: start the trust authority process."""

import sys

from trustpatrol.authority.process import main

sys.exit(main())
