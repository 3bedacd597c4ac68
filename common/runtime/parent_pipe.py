"""A child of the launcher ends when the launcher does, even after a ``kill -9`` of the launcher.

The launcher starts its children in sessions of their own (so that a Ctrl-C in the terminal reaches the
launcher only, which then stops them in order); without more, a launcher killed outright would leave them
running. So it gives each child a pipe as its stdin and keeps the write end; the kernel closes that end
when the launcher dies, however it dies, and the child reads end-of-file. A child started with
:data:`PARENT_PIPE_ENV` set watches its stdin (:func:`watch_parent`) and then stops as on SIGTERM (writing
its files), or exits at once if it does not stop within :data:`GRACE_S`. A process started by a person
(``trustpatrol robot`` in a shell) does not have the variable and ignores its stdin.
"""

from __future__ import annotations

import asyncio
import logging
import os
import signal

log = logging.getLogger(__name__)

__all__ = ["GRACE_S", "PARENT_PIPE_ENV", "watch_parent"]

#: Environment variable the launcher sets to "1" for a child whose stdin is the pipe from it.
PARENT_PIPE_ENV = "TRUSTPATROL_PARENT_PIPE"
#: Wall seconds a child whose parent died has to stop cleanly before it exits regardless.
GRACE_S = 10.0


def watch_parent(name: str) -> bool:
    """If :data:`PARENT_PIPE_ENV` says so, stop this process (``name`` in the log) once its stdin closes.

    Must be called with an event loop running; True if it watches.
    """
    if os.environ.get(PARENT_PIPE_ENV) != "1":
        return False
    loop = asyncio.get_running_loop()

    def readable() -> None:
        try:
            data = os.read(0, 4096)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if data:  # the launcher writes nothing; anything else is ignored
            return
        loop.remove_reader(0)
        log.warning("%s: the launcher is gone (its pipe closed): stopping", name)
        loop.call_later(GRACE_S, os._exit, 1)
        os.kill(os.getpid(), signal.SIGTERM)

    os.set_blocking(0, False)
    loop.add_reader(0, readable)
    return True
