import importlib.util
import os
import subprocess
import sys

HERE = os.path.dirname(__file__)
sys.path.insert(0, HERE)


def pytest_configure(config):
    """In the controller of a parallel run, where numba is installed: compile numba's
    shared loop in the background while the workers start (``numba_warmup.py``), so
    that they load it from numba's cache instead of each compiling it."""
    if hasattr(config, "workerinput") or not getattr(config.option, "numprocesses", None):
        return
    if importlib.util.find_spec("numba") is None:
        return
    config.numba_warmup = subprocess.Popen(
        [sys.executable, os.path.join(HERE, "numba_warmup.py")],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def pytest_unconfigure(config):
    proc = getattr(config, "numba_warmup", None)
    if proc is not None and proc.poll() is None:
        proc.kill()
        proc.wait()
