"""All-or-nothing file writes: temporary files in the target folder, then rename.

Every file hlle-uv writes (meshes, textures, metrics JSON, pictures) goes
through here, so a failure or Ctrl-C never leaves a half-written output.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .errors import InputError


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_files(folder, files):
    """Write all files or none.

    Parameters
    ----------
    folder : path
    files : dict of str to bytes
        File name inside ``folder`` to its content.

    Returns
    -------
    list of Path
        The files written, in order.

    Raises
    ------
    InputError
        A file cannot be written (the message names it).  Temporary files
        are removed, and so are files of this call already moved into place
        (a file they overwrote is not restored).
    """
    folder = Path(folder) if str(folder) else Path(".")
    temps: dict[str, str] = {}
    placed: list[Path] = []
    # mkstemp creates 0600 files; results should get the usual permissions.
    mode = 0o666 & ~_umask()
    current = folder
    try:
        for name, blob in files.items():
            current = folder / name
            fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=folder)
            temps[name] = tmp
            os.chmod(tmp, mode)
            with os.fdopen(fd, "wb") as handle:
                handle.write(blob)
        for name, tmp in temps.items():
            current = folder / name
            os.replace(tmp, current)
            placed.append(current)
    except BaseException as exc:
        for tmp in temps.values():
            Path(tmp).unlink(missing_ok=True)
        # A half-written result (an OBJ without its MTL...) is worse than
        # none, so files already moved into place go too.
        for final in placed:
            final.unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise InputError(f"cannot write {current}: {exc.strerror or exc}") from exc
        raise
    return placed


def write_bytes(path, data):
    """Write one file atomically; see :func:`write_files`.

    Returns
    -------
    Path
    """
    path = Path(path)
    return write_files(path.parent, {path.name: data})[0]
