"""Atomic file writes: the one implementation that every kstereo, data-loader and benchmark writer uses.

Convention:
    - The content goes to a temporary file beside the destination (same folder, so the rename
      cannot cross file systems), which is then renamed onto it with `os.replace`. A
      failure or an interrupt at any point leaves the old file (or none) and no temporary file:
      never a half-written one.
    - The file gets the usual permissions, ``0o666`` less the umask, not ``mkstemp``'s private
      ``0o600``.
    - ``fsync=False`` (default): no flush to disk; the write is atomic but may be lost in a power
      cut. ``fsync=True``: the file is fsynced before the rename and its folder after it, so that a
      completed call survives a crash (training checkpoints and logs). On platforms that cannot
      open a folder (Windows) the folder's fsync is skipped.
    - ``make_parents=False`` (default): a missing destination folder is an error
      (``FileNotFoundError``). ``make_parents=True`` creates it and its parents first.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

__all__ = ["atomic_write", "atomic_write_bytes", "atomic_write_text"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _fsync_file(path: str) -> None:
    # Windows' fsync (_commit) needs a handle opened for writing; POSIX accepts a read-only one.
    fd = os.open(path, os.O_RDWR if os.name == "nt" else os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_folder(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without folder handles (Windows)
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - file systems that refuse to fsync a folder
        pass
    finally:
        os.close(fd)


def atomic_write(
    path: str | os.PathLike[str],
    write: Callable[[str], None],
    *,
    fsync: bool = False,
    make_parents: bool = False,
) -> None:
    """Write a file atomically: ``write(tmp)`` fills a temporary file beside ``path``, then it is renamed.

    A failure (or interrupt) leaves neither a half-written ``path`` nor the temporary file. The
    file gets the usual permissions (``0o666`` less the umask), not ``mkstemp``'s private ``0o600``.

    Args:
        path: the destination.
        write: called with the temporary file's path (an existing empty file) to fill it.
        fsync: fsync the file before the rename and its folder after it (durable across a crash).
        make_parents: create the destination folder (and its parents) if missing.

    Raises:
        FileNotFoundError: if the destination folder does not exist and ``make_parents`` is false.
        NotADirectoryError: if the destination's folder is a file.

    Examples:
        >>> import tempfile, pathlib
        >>> target = pathlib.Path(tempfile.mkdtemp()) / "a.txt"
        >>> atomic_write(target, lambda tmp: pathlib.Path(tmp).write_text("hi"))
        >>> target.read_text()
        'hi'
    """
    dest = Path(path)
    folder = dest.parent
    if make_parents:
        folder.mkdir(parents=True, exist_ok=True)
    if not folder.is_dir():
        if folder.exists():
            raise NotADirectoryError(f"{dest}: cannot write it, expected {folder} to be a folder, got a file")
        raise FileNotFoundError(
            f"{dest}: cannot write it, the folder {folder} does not exist (create it first, or pass make_parents=True)"
        )
    fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".tmp", dir=folder)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        if fsync:
            _fsync_file(tmp)
        os.replace(tmp, dest)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    if fsync:
        _fsync_folder(folder)


def atomic_write_bytes(
    path: str | os.PathLike[str], data: bytes, *, fsync: bool = False, make_parents: bool = False
) -> None:
    """Write ``data`` to ``path`` atomically (`atomic_write`).

    Args:
        path: the destination.
        data: the content.
        fsync: fsync the file before the rename and its folder after it.
        make_parents: create the destination folder (and its parents) if missing.

    Raises:
        FileNotFoundError: if the destination folder does not exist and ``make_parents`` is false.

    Examples:
        >>> import tempfile, pathlib
        >>> target = pathlib.Path(tempfile.mkdtemp()) / "new" / "a.bin"
        >>> atomic_write_bytes(target, b"hi", make_parents=True)
        >>> target.read_bytes()
        b'hi'
    """

    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:
            f.write(data)

    atomic_write(path, write, fsync=fsync, make_parents=make_parents)


def atomic_write_text(
    path: str | os.PathLike[str],
    text: str,
    *,
    fsync: bool = False,
    make_parents: bool = False,
    encoding: str = "utf-8",
) -> None:
    r"""Write ``text`` to ``path`` atomically (`atomic_write`), encoded as ``encoding``, newlines as given.

    Args:
        path: the destination.
        text: the content; ``"\n"`` is written as is on every platform.
        fsync: fsync the file before the rename and its folder after it.
        make_parents: create the destination folder (and its parents) if missing.
        encoding: the text encoding.

    Raises:
        FileNotFoundError: if the destination folder does not exist and ``make_parents`` is false.

    Examples:
        >>> import tempfile, pathlib
        >>> target = pathlib.Path(tempfile.mkdtemp()) / "a.json"
        >>> atomic_write_text(target, "{}", fsync=True)
        >>> target.read_text()
        '{}'
    """
    atomic_write_bytes(path, text.encode(encoding), fsync=fsync, make_parents=make_parents)
