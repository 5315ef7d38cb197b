"""Reading the files a diagram names, in bounded time and memory.

Every file blocksim reads because a diagram says so (the diagram itself, its
subsystem files, a ``FromTable`` table) goes through here:

* only regular files are read: a FIFO, a device (``/dev/zero``), a socket or
  a directory is refused before anything is read, so nothing blocks;
* reads are capped (:attr:`~blocksim.limits.Limits.max_file_bytes` for
  diagrams, :attr:`~blocksim.limits.Limits.max_table_bytes` for tables): a
  file is never read past its cap plus one byte;
* an ``.npz`` archive is checked member by member from the ``.npy`` headers
  (dtype, shape) before any array is loaded, so a header claiming 10^12
  elements costs nothing;
* messages never quote the content of such a file (a table or subsystem path
  pointing at ``/etc/passwd`` says "not a numeric table", not its first
  line).

Errors are :class:`~blocksim.errors.DiagramError` without a location; the
caller adds the file, line and parameter that named the file.
"""

from __future__ import annotations

import io
import os
import stat

import numpy as np

from .errors import DiagramError
from . import limits as _limits

__all__ = ["read_capped", "read_npz_table", "read_csv_table", "MAX_NPY_HEADER"]

#: Longest ``.npy`` header read (numpy's own headers are under 64 KiB).
MAX_NPY_HEADER = 65536


def _kind(mode):
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def read_capped(path, limit, what="file", *, refuse_larger=True):
    """The bytes of the regular file ``path``, refused past ``limit`` bytes.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    limit : int
        Most bytes accepted.
    what : str
        How messages name the file ("diagram file", "table").
    refuse_larger : bool
        Raise for a file over ``limit`` (default); else return its first
        ``limit + 1`` bytes, for the caller to word the refusal.

    Returns
    -------
    bytes

    Raises
    ------
    DiagramError
        Missing, unreadable, not a regular file (FIFO, device, directory),
        a NUL byte in the name, or larger than ``limit``.
    """
    fname = os.fspath(path)
    if isinstance(fname, bytes) or "\x00" in fname:
        raise DiagramError(f"{what} name contains a NUL byte")
    try:
        # O_NONBLOCK: opening a FIFO without a writer must not block.
        fd = os.open(fname, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0)
                     | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise DiagramError(f"no such {what}") from None
    except IsADirectoryError:
        raise DiagramError(f"is a directory, expected a {what}") from None
    except OSError as exc:
        raise DiagramError(f"cannot read the {what}: {exc.strerror or type(exc).__name__}") \
            from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise DiagramError(f"is {_kind(st.st_mode)}, expected a {what} (a regular file)")
        if st.st_size > limit and refuse_larger:
            raise DiagramError(_too_large(what, st.st_size, limit))
        chunks, total = [], 0
        while True:
            chunk = os.read(fd, min(1 << 20, limit + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > limit:
                if not refuse_larger:
                    break
                raise DiagramError(_too_large(what, None, limit))
        return b"".join(chunks)
    except OSError as exc:
        raise DiagramError(f"cannot read the {what}: {exc.strerror or type(exc).__name__}") \
            from None
    finally:
        os.close(fd)


def _too_large(what, size, limit):
    name = "max_file_bytes" if what.startswith("diagram") or what.startswith("subsystem") \
        else "max_table_bytes"
    got = f" ({size} bytes)" if size is not None else ""
    return (f"{what} is larger than {limit} bytes{got}: limit {name}; raise it with "
            f"--limit {name}=N or blocksim.limits.using({name}=N)")


def read_npz_table(path, names=("t", "y")):
    """The arrays ``names`` of an ``.npz`` file, checked from their headers first.

    Returns
    -------
    arrays : dict of str to ndarray
        Only the members asked for (those present).
    members : list of str
        Every member of the archive (without ``.npy``), for messages.

    Raises
    ------
    DiagramError
        Not a regular file, larger than ``max_table_bytes``, not an NPZ
        archive, a member of a non-numeric dtype (objects are never loaded),
        or headers declaring more than ``max_param_elements`` elements or
        ``max_table_bytes`` bytes.
    """
    import zipfile

    lim = _limits.current()
    data = read_capped(path, lim.max_table_bytes, "table")
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
    except (zipfile.BadZipFile, ValueError, OSError):
        raise DiagramError("not an NPZ archive (expected arrays 't' and 'y' saved by "
                           "numpy.savez)") from None
    out = {}
    with archive:
        members = {n[:-4] if n.endswith(".npy") else n: n for n in archive.namelist()}
        total_bytes = 0
        for name in names:
            if name not in members:
                continue
            info = archive.getinfo(members[name])
            try:
                with archive.open(info) as f:
                    version = np.lib.format.read_magic(f)
                    reader = {(1, 0): np.lib.format.read_array_header_1_0,
                              (2, 0): np.lib.format.read_array_header_2_0}.get(version)
                    if reader is None:
                        raise ValueError("unsupported .npy version")
                    shape, _, dtype = reader(f, max_header_size=MAX_NPY_HEADER)
                    if dtype.kind not in "biuf" or dtype.hasobject:
                        raise DiagramError(f"NPZ member {name!r} is not an array of real "
                                           f"numbers (dtype {dtype.str})")
                    count = int(np.prod(shape, dtype=object)) if shape else 1
                    if count > lim.max_param_elements:
                        raise DiagramError(f"NPZ member {name!r} declares {count} elements, "
                                           f"more than the limit max_param_elements = "
                                           f"{lim.max_param_elements}")
                    total_bytes += count * dtype.itemsize
                    if total_bytes > lim.max_table_bytes:
                        raise DiagramError(f"NPZ arrays declare {total_bytes} bytes, more than "
                                           f"the limit max_table_bytes = "
                                           f"{lim.max_table_bytes}")
                    if info.file_size > lim.max_table_bytes:
                        raise DiagramError(f"NPZ member {name!r} is larger than the limit "
                                           f"max_table_bytes = {lim.max_table_bytes}")
                with archive.open(info) as f:
                    out[name] = np.lib.format.read_array(f, allow_pickle=False,
                                                         max_header_size=MAX_NPY_HEADER)
            except DiagramError:
                raise
            except (ValueError, OSError, EOFError, zipfile.BadZipFile, RuntimeError,
                    NotImplementedError):
                raise DiagramError(f"NPZ member {name!r} is not a valid .npy array") from None
        return out, sorted(members)


def read_csv_table(path):
    """Header names and the numeric table of a CSV file ``t,name,...``.

    Returns
    -------
    header : list of str
    table : ndarray, shape (rows, columns)

    Raises
    ------
    DiagramError
        Not a regular file, over ``max_table_bytes``, not UTF-8, no header
        ``t,...``, or a line that is not numbers; the message never quotes
        the file.
    """
    lim = _limits.current()
    data = read_capped(path, lim.max_table_bytes, "table")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise DiagramError("not UTF-8 text (expected a CSV table with a header "
                           "'t,name,...')") from None
    first, _, rest = text.partition("\n")
    header = [h.strip() for h in first.strip().split(",")]
    if not header or header[0] != "t" or len(header) < 2 or len(first) > 10_000:
        raise DiagramError("not a table: the first line must be a CSV header 't,name,...'")
    try:
        table = np.loadtxt(io.StringIO(rest), delimiter=",", ndmin=2)
    except ValueError:
        raise DiagramError("not a numeric table: every line after the header must be "
                           "numbers separated by commas") from None
    if table.size > lim.max_param_elements:
        raise DiagramError(f"table has {table.size} numbers, more than the limit "
                           f"max_param_elements = {lim.max_param_elements}")
    return header, table
