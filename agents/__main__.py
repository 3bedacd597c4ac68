"""``python -m trustpatrol.agents``: start one robot process."""

import sys

from trustpatrol.agents.process import main

sys.exit(main())
