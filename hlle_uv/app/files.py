"""The files a run reads and writes, checked before any work.

Inputs must be regular files (:func:`check_input_file`): a FIFO would block
the read forever and ``/dev/zero`` would fill memory.

Every file a run will write (the mesh, an OBJ's MTL and image, the metrics
JSON, pictures) is known from the options alone.  :func:`check_plan`
compares them with every input and with each other, by the file they
finally name (symlinks and hard links included), and checks that each
one's folder exists and is writable, so that a mistake costs nothing: a
collision is a usage error (exit 2) and an unwritable folder a bad input
(exit 1), both before the mesh is read.
"""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass, field
from pathlib import Path

from hlle_uv.errors import InputError, UsageError

#: Output formats of the mesh, by suffix.
MESH_SUFFIXES = (".glb", ".obj")


def check_input_file(path, what="file"):
    """Refuse an input that is missing or not a regular file.

    Symlinks are followed; the file they end at must be regular.  Nothing
    is opened, so a FIFO cannot block.

    Raises
    ------
    InputError
        One line that says what ``path`` is instead.
    """
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise InputError("file not found" if what == "file" else f"{what} file not found") \
            from None
    except OSError as exc:
        raise InputError(f"cannot read the {what}: {exc.strerror or exc}") from exc
    if stat.S_ISREG(mode):
        return
    if stat.S_ISDIR(mode):
        raise InputError(f"the {what} is a directory, not a file")
    kind = ("a named pipe" if stat.S_ISFIFO(mode) else "a device" if stat.S_ISCHR(mode)
            or stat.S_ISBLK(mode) else "a socket" if stat.S_ISSOCK(mode) else "not a regular file")
    raise InputError(f"the {what} is {kind}, not a regular file")


#: Largest input file read, in bytes.  Reading a mesh holds the file's
#: bytes and, for text formats, about as much again in tokens and arrays;
#: past a few GB a mesh (tens of millions of vertices) is beyond what the
#: pipeline flattens on one machine anyway.
MAX_INPUT_BYTES = 4 << 30


def read_input_file(path, what="file", *, max_bytes=MAX_INPUT_BYTES) -> bytes:
    """The bytes of a regular file, read with :func:`check_input_file`'s checks.

    The type is checked on the path and again on the descriptor (opened
    non-blocking, so a FIFO swapped in meanwhile cannot block), and the
    size is bounded before anything is read.

    Raises
    ------
    InputError
        As :func:`check_input_file`, a file over ``max_bytes``, or a read error.
    """
    check_input_file(path, what)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
        with open(fd, "rb", buffering=0) as stream:
            info = os.fstat(fd)
            if not stat.S_ISREG(info.st_mode):
                raise InputError(f"the {what} is not a regular file")
            if info.st_size > max_bytes:
                raise InputError(f"the {what} is too large: {info.st_size:,} bytes "
                                 f"(at most {max_bytes:,})")
            return stream.read(info.st_size)
    except OSError as exc:
        raise InputError(f"cannot read the {what}: {exc.strerror or exc}") from exc


def textured_mesh_files(path, texture_suffix) -> list[Path]:
    """The files :func:`hlle_uv.formats.write_textured` writes for ``path``.

    Parameters
    ----------
    path : path
        A ``.glb`` or ``.obj`` path.
    texture_suffix : str
        ``'.png'`` or ``'.jpg'`` (:attr:`hlle_uv.formats.texture.Texture.suffix`).

    Returns
    -------
    list of Path
        The GLB alone, or the OBJ, its MTL and its image.
    """
    path = Path(path)
    if path.suffix.lower() != ".obj":
        return [path]
    return [path, path.with_name(path.stem + ".mtl"), path.with_name(path.stem + texture_suffix)]


@dataclass(frozen=True)
class Output:
    """One file a run writes, and what it is (for messages)."""

    path: Path
    role: str


@dataclass
class Plan:
    """Inputs and outputs of one run.

    Attributes
    ----------
    inputs : list of (Path, str)
        Files the run reads, with their role (``'mesh'``, ``'texture'``).
    outputs : list of Output
    """

    inputs: list = field(default_factory=list)
    outputs: list = field(default_factory=list)

    def read(self, path, role):
        if path is not None:
            self.inputs.append((Path(path), role))
        return self

    def write(self, path, role):
        # '-' is standard output, which is not a file of ours to check.
        if path is not None and str(path) != "-":
            self.outputs.append(Output(Path(path), role))
        return self


def _identity(path: Path):
    """What file ``path`` names: its inode when it exists, else its resolved path."""
    try:
        info = os.stat(path)
    except OSError:
        return ("path", os.path.realpath(path))
    return ("inode", info.st_dev, info.st_ino)


def _is_special(path: Path) -> bool:
    """An existing output that is not a regular file or a folder (a device, a pipe)."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return not (stat.S_ISREG(mode) or stat.S_ISDIR(mode))


def _check_folder(output: Output):
    path = output.path
    try:
        if stat.S_ISDIR(os.stat(path).st_mode):
            raise UsageError(f"{output.role} {path} is a folder")
    except OSError:
        pass
    # A symlink's own folder does not matter: its target is replaced.
    target = Path(os.path.realpath(path)) if path.is_symlink() else path
    folder = target.parent
    if not folder.is_dir():
        raise InputError(f"cannot write {path}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"cannot write {path}: no permission to write in {folder}")


def check_plan(plan: Plan, *, folders=True):
    """Refuse a plan that would overwrite an input or write one file twice.

    ``folders=False`` leaves out the check of the outputs' folders (for
    folders the run makes itself).

    Raises
    ------
    UsageError
        An output names an input file or another output (exit 2).
    InputError
        An output's folder does not exist or is not writable (exit 1).
    """
    seen = {}
    for path, role in plan.inputs:
        seen.setdefault(_identity(path), f"the input {role} {path}")
    for output in plan.outputs:
        if _is_special(output.path):
            continue  # /dev/null or a pipe may take several outputs
        key = _identity(output.path)
        if key in seen:
            raise UsageError(f"{output.role} {output.path} would overwrite {seen[key]}; "
                             "choose another path")
        seen[key] = f"the {output.role} {output.path}"
    for output in plan.outputs:
        if folders and not _is_special(output.path):
            _check_folder(output)
