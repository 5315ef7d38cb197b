"""One numba compilation for processes that start together.

The shared loop (:mod:`.loop_generic`) takes about ten seconds to compile the
first time on a machine. Processes that need it at the same moment (a sweep's
Dask workers, a test run's xdist workers) would each compile it. Under
:func:`compile_once` the first of them compiles and writes numba's disk cache
while the others wait on a lock file, then load that cache in a fraction of a
second.
"""

from __future__ import annotations

import contextlib
import os

__all__ = ["compile_once"]


def compile_once(dispatcher, args, folder):
    """Compile ``dispatcher`` for ``args`` under a lock shared by every process.

    Nothing is done where the dispatcher has a compilation in this process
    already; else its compilation for the types of ``args`` is loaded from
    numba's cache or made (and cached) while holding ``folder/numba.lock``.

    Parameters
    ----------
    dispatcher : numba dispatcher
        A function jitted with ``cache=True``.
    args : tuple
        The arguments of the call to come: their numba types (as the
        dispatcher itself types them) are the signature compiled.
    folder : str
        Directory of the lock file, created where missing.
    """
    if dispatcher.signatures:
        return
    signature = tuple(dispatcher.typeof_pyval(a) for a in args)
    with _locked(os.path.join(folder, "numba.lock")):
        dispatcher.compile(signature)


@contextlib.contextmanager
def _locked(path):
    """An exclusive ``flock`` on ``path`` (where the OS has none, or the file cannot
    be made, a read-only home say: no lock, each process compiles)."""
    try:
        import fcntl

        os.makedirs(os.path.dirname(path), exist_ok=True)
        f = open(path, "a")
    except (ImportError, OSError):
        f = None
    if f is None:       # (outside the handler: an error of the body is not chained to it)
        yield
        return
    with f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
