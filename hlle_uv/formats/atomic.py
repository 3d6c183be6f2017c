"""All-or-nothing file writes.

Every file hlle-uv writes (meshes, textures, metrics JSON, pictures) goes
through here, so a failure, Ctrl-C or a killed process never leaves a
half-written output in place of a result.

How a file reaches its path:

* a regular file (or a path that does not exist yet) is written to an
  anonymous temporary file in the target's folder (``O_TMPFILE``: it has
  no name, so a killed run leaves nothing behind), which is then given a
  name and renamed over the target;
* a symlink is written through: the file it points to is replaced, the
  link stays;
* anything else that exists (``/dev/stdout``, a pipe, a terminal) is
  written to directly: renaming over a device node would replace the node
  with a regular file.

Where the file system has no ``O_TMPFILE``, the temporary file gets a name
that records the writing process (``.<name>.<pid>.hlle-uv.tmp``); a later
write into the same folder removes such files of processes that no longer
exist.
"""

from __future__ import annotations

import errno
import os
import re
import stat
from pathlib import Path

from hlle_uv.errors import InputError

#: Temporary names: ``.<final name>.<pid>.hlle-uv.tmp``.
_TEMP_NAME = re.compile(r"^\..+\.(\d+)\.hlle-uv\.tmp$")

# File systems that do not support O_TMPFILE answer with one of these.
_NO_TMPFILE = {errno.EOPNOTSUPP, errno.EISDIR, errno.EINVAL, errno.ENOENT}


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _temp_name(name: str) -> str:
    return f".{name}.{os.getpid()}.hlle-uv.tmp"


def _process_exists(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: it exists
        return True
    return True


def remove_stale_temporaries(folder) -> list[Path]:
    """Remove temporary files that killed hlle-uv processes left in ``folder``.

    Only names of :data:`_TEMP_NAME`'s form whose process is gone.

    Returns
    -------
    list of Path
        The files removed.
    """
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        match = _TEMP_NAME.match(entry.name)
        if match is None or int(match.group(1)) == os.getpid():
            continue
        if _process_exists(int(match.group(1))):
            continue
        try:
            if entry.is_file(follow_symlinks=False):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
        except OSError:
            pass
    return removed


def resolve_target(path) -> tuple[Path, bool]:
    """Where writing ``path`` really writes, and whether it is written in place.

    Returns
    -------
    target : Path
        ``path`` itself, or for a symlink the file it finally points to.
    direct : bool
        True for an existing path that is not a regular file (a device, a
        pipe): it is opened and written, never replaced.
    """
    path = Path(path)
    try:
        info = os.stat(path)  # follows symlinks
    except FileNotFoundError:
        info = None
    except OSError as exc:
        raise InputError(f"cannot write {path}: {exc.strerror or exc}") from exc
    if info is not None and not stat.S_ISREG(info.st_mode):
        if stat.S_ISDIR(info.st_mode):
            raise InputError(f"cannot write {path}: it is a folder")
        return path, True
    if path.is_symlink():
        return Path(os.path.realpath(path)), False
    return path, False


class _Pending:
    """One file's content, written but not yet in place."""

    def __init__(self, target: Path, data: bytes, mode: int):
        self.target = target
        self.data = data
        self.mode = mode
        self.fd = None
        self.named = None  # the temporary name, once it has one
        self.old = None  # the replaced file's second name, until the write holds

    def write_anonymous(self):
        folder = str(self.target.parent) or "."
        try:
            self.fd = os.open(folder, os.O_TMPFILE | os.O_WRONLY | os.O_CLOEXEC, self.mode)
        except (AttributeError, OSError) as exc:
            if isinstance(exc, OSError) and exc.errno not in _NO_TMPFILE:
                raise
            self.fd = None
        if self.fd is None:
            self.named = self.target.parent / _temp_name(self.target.name)
            self.fd = os.open(self.named, os.O_CREAT | os.O_EXCL | os.O_WRONLY | os.O_CLOEXEC,
                              self.mode)
        _write_all(self.fd, self.data)
        # O_TMPFILE files are created with the mode given; a named one may
        # have been narrowed by the umask the same way, so this is the mode.
        os.fchmod(self.fd, self.mode)

    def give_name(self):
        if self.named is None:
            name = self.target.parent / _temp_name(self.target.name)
            try:
                os.unlink(name)  # our own pid: a leftover of this very process
            except FileNotFoundError:
                pass
            # linkat(AT_SYMLINK_FOLLOW) of the descriptor's /proc entry names
            # the anonymous file; os.link calls linkat (not link, which
            # would try to link the /proc entry itself) only when given a
            # directory descriptor.
            folder_fd = os.open(str(self.target.parent) or ".", os.O_RDONLY | os.O_DIRECTORY)
            try:
                os.link(f"/proc/self/fd/{self.fd}", name.name, src_dir_fd=folder_fd,
                        dst_dir_fd=folder_fd, follow_symlinks=True)
            finally:
                os.close(folder_fd)
            self.named = name
        os.close(self.fd)
        self.fd = None

    def keep_old(self):
        """Keep the file about to be replaced under a second name (a hard link)."""
        old = self.target.parent / _temp_name(self.target.name + ".old")
        try:
            os.unlink(old)
        except FileNotFoundError:
            pass
        try:
            os.link(self.target, old, follow_symlinks=False)
        except OSError:  # nothing there, or no hard links here: nothing to restore
            return
        self.old = old

    def restore_old(self):
        try:
            if self.old is not None:
                os.replace(self.old, self.target)
                self.old = None
            else:
                os.unlink(self.target)
        except OSError:
            pass

    def drop_old(self):
        if self.old is not None:
            try:
                os.unlink(self.old)
            except OSError:
                pass
            self.old = None

    def discard(self):
        if self.fd is not None:
            try:
                os.close(self.fd)
            except OSError:
                pass
            self.fd = None
        if self.named is not None:
            try:
                os.unlink(self.named)
            except OSError:
                pass
            self.named = None


def _write_all(fd: int, data: bytes):
    view = memoryview(data)
    while view:
        written = os.write(fd, view)
        view = view[written:]


def write_files(folder, files):
    """Write all files of one folder or none; see :func:`write_all`.

    Parameters
    ----------
    folder : path
    files : dict of str to bytes
        File name inside ``folder`` to its content.

    Returns
    -------
    list of Path
    """
    folder = Path(folder) if str(folder) else Path(".")
    return write_all({folder / name: blob for name, blob in files.items()})


def write_all(files):
    """Write all files or none.

    Parameters
    ----------
    files : dict of path to bytes
        Each file's path (in any folder) to its content.

    Returns
    -------
    list of Path
        The paths written, in order (as given, also where a path is a
        symlink and its target was replaced).

    Raises
    ------
    InputError
        A file cannot be written (the message names it).  Temporary files
        are removed, and so are files of this call already moved into place;
        the files they replaced are restored.
    """
    # The result files get the usual permissions of a new file.
    mode = 0o666 & ~_umask()
    pending: list[_Pending] = []
    direct: list[tuple[Path, bytes]] = []
    given: list[Path] = []
    placed: list[Path] = []
    current = None
    try:
        for path, blob in files.items():
            current = Path(path)
            given.append(current)
            target, in_place = resolve_target(current)
            if in_place:
                direct.append((target, blob))
            else:
                pending.append(_Pending(target, blob, mode))
        for folder_of in {p.target.parent for p in pending}:
            remove_stale_temporaries(folder_of)
        for item in pending:
            current = item.target
            item.write_anonymous()
        for item in pending:
            current = item.target
            item.give_name()
        for item in pending:
            current = item.target
            item.keep_old()
            os.replace(item.named, item.target)
            item.named = None
            placed.append(item)
        for target, blob in direct:
            current = target
            with open(target, "wb") as handle:
                handle.write(blob)
    except BaseException as exc:
        for item in pending:
            item.discard()
            if item not in placed:
                item.drop_old()
        # A half-written result (an OBJ without its MTL...) is worse than
        # none: files already moved into place go again, and the files they
        # replaced come back.
        for item in placed:
            item.restore_old()
        if isinstance(exc, OSError):
            raise InputError(f"cannot write {current}: {exc.strerror or exc}") from exc
        raise
    for item in pending:
        item.drop_old()
    return given


def write_bytes(path, data):
    """Write one file atomically; see :func:`write_files`.

    Returns
    -------
    Path
    """
    path = Path(path)
    return write_files(path.parent, {path.name: data})[0]
