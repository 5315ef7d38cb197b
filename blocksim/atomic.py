"""Files written atomically: complete or not at all, with ordinary permissions.

A file is written to a temporary in its own folder, then renamed onto its
name (:func:`os.replace`, atomic on one file system), so a reader never sees
half a file and a failed write leaves an existing file as it was. The
temporary is created the way :func:`open` creates a file, with mode
``0o666 & ~umask`` (``tempfile.mkstemp`` would give ``0o600``), so the file
in place has the permissions any other program's output would have.

Every file blocksim writes goes through here: results (``Result.to_csv``,
``Result.to_npz``), diagram files (:func:`blocksim.format.writer.write`) and
the outputs of the command line.
"""

from __future__ import annotations

import os

__all__ = ["atomic_write", "temporary_beside", "discard", "SUFFIX"]

#: Suffix of the temporaries (what a clean-up looks for).
SUFFIX = ".tmp"


def temporary_beside(path):
    """Create a new, empty temporary file in the folder of ``path``.

    Parameters
    ----------
    path : str or os.PathLike
        The file that the temporary will replace.

    Returns
    -------
    str
        The temporary's path, ``.NAME.XXXXXXXX.tmp`` next to ``path``; its
        mode is ``0o666`` less the umask, as with :func:`open`. Rename it
        onto ``path`` with :func:`os.replace` or remove it with
        :func:`discard`.

    Raises
    ------
    OSError
        The folder does not exist or is not writable.
    """
    import secrets      # (here: its import, with hmac and random, is 5 ms of blocksim's)

    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    base = os.path.basename(path)
    while True:
        tmp = os.path.join(folder, f".{base}.{secrets.token_hex(4)}{SUFFIX}")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        os.close(fd)
        return tmp


def discard(tmp):
    """Remove the temporary ``tmp`` if it still exists."""
    try:
        os.unlink(tmp)
    except OSError:
        pass


def atomic_write(path, write, *, text=True):
    """Write ``path`` through a temporary beside it, then rename it into place.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write.
    write : callable
        ``write(f)`` writes the content to the open file ``f``.
    text : bool
        Open ``f`` as UTF-8 text (default) or as binary.

    Notes
    -----
    When ``write`` raises, the temporary is removed and the exception
    propagates; ``path`` is left as it was.
    """
    path = os.fspath(path)
    tmp = temporary_beside(path)
    try:
        with open(tmp, "w", encoding="utf-8") if text else open(tmp, "wb") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        discard(tmp)
        raise
