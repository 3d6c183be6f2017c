"""Ctrl-C that arrives while C code is calling back into Python.

numba compiles the loops of :mod:`hlle_uv.kernels` on their first use
after an install, and llvmlite calls back into Python while it does. An
interrupt raised in such a callback cannot unwind through the C code:
Python prints it as "Exception ignored ... Traceback" on stderr and drops
it, and the run goes on. The handlers here put such an interrupt off by a
moment (the signal is sent again), until it lands where it can unwind.
"""

from __future__ import annotations

import os
import signal
import threading

#: Seconds an interrupt that found the main thread inside a callback waits.
RETRY_SECONDS = 0.05


def deferred(signum, frame):
    """Whether an interrupt at ``frame`` must wait; if so, ``signum`` is sent again soon.

    Parameters
    ----------
    signum : int
    frame : frame or None
        The frame the signal handler interrupted.
    """
    while frame is not None:
        if "llvmlite" in frame.f_code.co_filename:
            retry = threading.Timer(RETRY_SECONDS, os.kill, (os.getpid(), signum))
            retry.daemon = True
            retry.start()
            return True
        frame = frame.f_back
    return False


def _keyboard_interrupt(signum, frame):
    if deferred(signum, frame):
        return
    raise KeyboardInterrupt


def install_sigint_handler():
    """Ctrl-C raises KeyboardInterrupt as Python's own handler does, but never
    inside a callback (:func:`deferred`).  Left alone where SIGINT is
    ignored or handled by the program already, and off the main thread."""
    if threading.current_thread() is not threading.main_thread():
        return
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _keyboard_interrupt)
