"""``python -m trustpatrol.agents``: start one robot process."""

import sys

from trustpatrol.common.runtime.blas_threads import one_blas_thread

one_blas_thread()  # before the process module imports numpy

from trustpatrol.agents.process import main

sys.exit(main())
