"""Interrupts that land inside llvmlite's callbacks wait until they can unwind."""

import signal
import sys
import time

import pytest

from hlle_uv import interrupts


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_an_interrupt_inside_a_callback_is_sent_again():
    received = []
    previous = signal.signal(signal.SIGUSR1, lambda signum, frame: received.append(frame))
    try:
        # A frame of code from llvmlite's package, as a callback would run.
        namespace = {}
        exec(compile("import sys\ndef here():\n    return sys._getframe()\n",
                     "/site-packages/llvmlite/binding/executionengine.py", "exec"), namespace)
        inside = namespace["here"]()
        assert interrupts.deferred(signal.SIGUSR1, inside)
        deadline = time.monotonic() + 5
        while not received and time.monotonic() < deadline:
            time.sleep(0.01)
        assert received  # the signal came again
        assert not interrupts.deferred(signal.SIGUSR1, sys._getframe())
    finally:
        signal.signal(signal.SIGUSR1, previous)


def test_sigint_handler_leaves_an_ignored_sigint_alone():
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        interrupts.install_sigint_handler()
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        signal.signal(signal.SIGINT, signal.default_int_handler)
        interrupts.install_sigint_handler()
        handler = signal.getsignal(signal.SIGINT)
        assert handler is not signal.default_int_handler
        with pytest.raises(KeyboardInterrupt):
            handler(signal.SIGINT, sys._getframe())
    finally:
        signal.signal(signal.SIGINT, previous)
