"""One OpenBLAS thread for this package's processes: set before numpy is imported.

numpy and scipy each load their own OpenBLAS, which starts a thread per core at import; each thread spins idle
for a while before it sleeps. Measured on 2 cores: importing numpy and scipy.special took 0.40-0.50 CPU s with
them and 0.28-0.30 without, and the threads kept spinning for more than a second afterwards (CPU/wall 1.1 while
the main thread ran alone). No core multiplies matrices, so the threads would never work. A value set by the user
wins; a library user's own process is left alone (only the commands call this).
"""

from __future__ import annotations

import os

__all__ = ["one_blas_thread"]


def one_blas_thread() -> None:
    """``OPENBLAS_NUM_THREADS=1`` unless it is set; inherited by every child process started afterwards."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
