"""Subsystem files read once, and the instance count checked before expanding.

A diagram whose 22 files each include the next twice holds 2^21 block
instances, though every file is tiny and no file includes itself. The loader
expands subsystems by copying them, so before it starts,
:func:`count_instances` walks the tree of subsystem references with one read
(and one parse) per distinct file, memoized, and refuses the diagram when
the total passes :attr:`~blocksim.limits.Limits.max_blocks`. The parsed files
are kept in a :class:`SubsystemFiles` cache that the loader then reads from,
so a subsystem used a hundred times is read once.

The walk is lenient: a file it cannot read or parse counts as no blocks (the
loader reports it, located, when it gets there). It refuses, located at the
reference, a subsystem file name with a NUL byte.
"""

from __future__ import annotations

import os

from ..errors import DiagramError, LimitError, location_fields
from .. import limits as _limits
from .yamlsafe import YMap, read_yaml

__all__ = ["SubsystemFiles", "count_instances"]


class SubsystemFiles:
    """Parsed subsystem files by real path; each is read at most once.

    A read error is remembered and raised again at every later read.
    """

    def __init__(self):
        self._docs = {}
        self._real = {}

    def realpath(self, path):
        """``os.path.realpath(path)``, cached (a subsystem used 10^4 times resolves once)."""
        real = self._real.get(path)
        if real is None:
            real = self._real[path] = os.path.realpath(path)
        return real

    def read(self, path):
        """The top mapping of the subsystem file ``path`` (see :func:`read_yaml`).

        Raises
        ------
        DiagramError
            As :func:`~blocksim.format.yamlsafe.read_yaml` with
            ``require_version`` (a file that is not a diagram is refused
            without quoting it).
        """
        try:
            key = self.realpath(path)
        except (ValueError, OSError):
            key = path
        if key not in self._docs:
            try:
                from .loader import FILE_KEYS
                self._docs[key] = read_yaml(path, require_version=FILE_KEYS)
            except DiagramError as err:
                self._docs[key] = err
        doc = self._docs[key]
        if isinstance(doc, DiagramError):
            raise DiagramError(doc.message, file=doc.file, line=doc.line, column=doc.column)
        return doc


def _copies(key):
    """Instances a block key makes: an array ``name[i in 1..50]`` with literal bounds 50.

    Bounds given by expressions count 1 (the arrays' own budget bounds them).
    """
    from .arrays import parse_array_key

    array = parse_array_key(key)
    if array is None:
        return 1
    try:
        return max(0, int(array.last) - int(array.first) + 1)
    except ValueError:
        return 1


def _check_path(spec, where):
    if "\x00" in spec:
        raise DiagramError("subsystem file name contains a NUL byte", **location_fields(where))


def count_instances(doc, file, base_dir, files=None, limit=None):
    """Block instances of a diagram after subsystem expansion, refused past ``limit``.

    Parameters
    ----------
    doc : YMap
        The top mapping of the diagram file.
    file : str
        Its name (for messages).
    base_dir : str
        Where its relative subsystem file names are resolved.
    files : SubsystemFiles, optional
        The cache to read subsystem files through (a new one by default).
    limit : int, optional
        Most instances (default: :attr:`~blocksim.limits.Limits.max_blocks`).

    Returns
    -------
    count : int
        The number of regular (non-subsystem) block instances.
    files : SubsystemFiles
        The cache, holding every subsystem file read.

    Raises
    ------
    DiagramError
        More than ``limit`` instances (the message gives the count and the
        limit), or a subsystem file name with a NUL byte.
    """
    from .params import resolve_path

    files = files if files is not None else SubsystemFiles()
    limit = limit if limit is not None else _limits.current().max_blocks
    memo = {}      # real path -> instances of one copy of that file
    active = set()  # real paths being counted (a cycle counts 0: the loader reports it)

    def body(mapping, here):
        blocks = mapping.get("blocks") if isinstance(mapping, YMap) else None
        if not isinstance(blocks, YMap):
            return 0
        total = 0
        for name, entry in blocks.items():
            copies = _copies(name)
            if not isinstance(entry, YMap) or "subsystem" not in entry:
                total += copies
                continue
            spec = entry["subsystem"]
            if isinstance(spec, YMap):
                total += copies * body(spec, here)
            elif isinstance(spec, str):
                _check_path(spec, entry.value_where.get("subsystem"))
                total += copies * one_file(resolve_path(spec, here))
            if total > limit:
                raise LimitError(
                    f"more than {limit} block instances"
                    + (" after expanding the subsystems (each use of a subsystem copies its "
                       "blocks)" if memo or active else "")
                    + f"; limit max_blocks: raise it with --limit max_blocks=N or "
                      f"blocksim.limits.using(max_blocks=N) if this is intended",
                    limit="max_blocks", needed=total, allowed=limit, file=file)
        return total

    def one_file(path):
        try:
            real = files.realpath(path)
        except (ValueError, OSError):
            return 0
        if real in memo:
            return memo[real]
        if real in active:
            return 0
        try:
            child = files.read(path)
        except DiagramError:
            return 0
        active.add(real)
        try:
            memo[real] = n = body(child, os.path.dirname(path))
        finally:
            active.discard(real)
        return n

    return body(doc, base_dir), files
