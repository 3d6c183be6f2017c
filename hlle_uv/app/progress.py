"""Progress lines on stderr: a file's stages, a batch's files.

Each is one line that updates in place, meant for a terminal only: the
caller enables it when stderr is one (and the log level lets info
through), so that logs and CI output never hold carriage returns.
"""

from __future__ import annotations

import sys
import time


def _write_stderr(text):
    sys.stderr.write(text)
    sys.stderr.flush()


class StageProgress:
    """Stage, share of stages done and elapsed seconds on one updating stderr line.

    The share counts stages in the order of ``pipeline.STAGES`` between
    loading and writing; stages that do not run on an input are passed
    over.  Called as ``progress(stage, fraction, detail=None)`` by
    :func:`hlle_uv.app.job.map_file` and :func:`hlle_uv.unwrap`.

    Parameters
    ----------
    enabled : bool
        ``False``: every call does nothing.
    write : callable, optional
        ``write(text)`` puts text on stderr without a newline (default:
        ``sys.stderr``, flushed).  The command line passes its own, so that
        these lines and its messages go through one stream writer.
    """

    def __init__(self, enabled, *, write=None):
        self.enabled = enabled
        self._write = write or _write_stderr
        self._shown = False
        self._start = None

    def __call__(self, stage, fraction, detail=None):
        if not self.enabled:
            return
        from hlle_uv.pipeline import STAGES

        order = ("load",) + STAGES + ("write",)
        if self._start is None:
            self._start = time.perf_counter()
        position = order.index(stage) if stage in order else len(order) - 1
        percent = 100.0 * (position + min(max(fraction, 0.0), 1.0)) / len(order)
        state = " done" if fraction >= 1.0 else (f": {detail}" if detail else " ...")
        elapsed = time.perf_counter() - self._start
        self._write(f"\r\033[Khlle-uv: [{percent:3.0f}% {elapsed:5.1f} s] {stage}{state}")
        self._shown = True

    def close(self):
        """Clear the line, if one is shown, so that the next message starts clean."""
        if self._shown:
            self._write("\r\033[K")
            self._shown = False


class BatchProgress:
    """A one-line batch progress bar on stderr: files done, failed, seconds.

    Called with each finished file's record (see
    :mod:`hlle_uv.app.outcomes`).
    """

    def __init__(self, total, *, enabled, width=30):
        self.total = total
        self.enabled = enabled and total > 0
        self.width = width
        self.done = 0
        self.failed = 0
        self.start = time.perf_counter()
        self.draw()

    def draw(self):
        if not self.enabled:
            return
        filled = self.width * self.done // self.total
        bar = "#" * filled + "." * (self.width - filled)
        extra = f", {self.failed} failed" if self.failed else ""
        elapsed = time.perf_counter() - self.start
        sys.stderr.write(f"\r\033[Khlle-uv: [{bar}] {self.done}/{self.total} files{extra}, "
                         f"{elapsed:.0f} s")
        sys.stderr.flush()

    def clear(self):
        if self.enabled:
            sys.stderr.write("\r\033[K")
            sys.stderr.flush()

    def __call__(self, record):
        self.done += 1
        self.failed += record["status"] != "ok"
        self.draw()


__all__ = ["BatchProgress", "StageProgress"]
