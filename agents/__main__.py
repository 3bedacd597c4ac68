"""``python -m agents``: start one robot process."""

import sys

from agents.robot import main

sys.exit(main())
