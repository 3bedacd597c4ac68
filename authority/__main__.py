"""``python -m trustpatrol.authority``: start the trust authority process."""

import sys

from trustpatrol.common.runtime.blas_threads import one_blas_thread

one_blas_thread()  # before the process module imports numpy

from trustpatrol.authority.process import main

sys.exit(main())
