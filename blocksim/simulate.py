"""The library entry point :func:`simulate`."""

from __future__ import annotations

import os

from .compile import compile_diagram
from .errors import OptionError
from .solvers.driver import Options, run

__all__ = ["simulate", "simulation_options"]

_OPTION_NAMES = ("t_final", "t0", "solver", "dt", "rtol", "atol", "max_step",
                 "output_interval", "output_times", "log_states", "progress",
                 "zero_crossings", "backend")
#: Options of compilation (see :func:`~blocksim.compile.plan.compile_diagram`).
_LOOP_NAMES = ("algebraic_loops", "loop_rtol", "loop_atol", "loop_max_iter")


def simulate(diagram, *, fuse=True, limits=None, **options):
    """Simulate a diagram.

    Parameters
    ----------
    diagram : Diagram, Plan, str or os.PathLike
        What to run: a diagram file (loaded as it is written, without
        variants; :func:`blocksim.load` takes those), a loaded diagram, or a
        :class:`~blocksim.compile.plan.Plan` (skips compiling).
    t_final : float
        End time in s (default: the diagram's ``simulation`` section, else 10).
    t0 : float
        Start time in s, default 0.
    solver : str
        ``"euler"``, ``"heun"``, ``"rk4"`` (fixed step, need ``dt``) or
        ``"RK45"`` (default), ``"DOP853"``, ``"Radau"``, ``"BDF"``, ``"LSODA"``.
    dt : float
        Step of the fixed-step solvers, s.
    rtol, atol : float
        Tolerances of the adaptive solvers (default 1e-6, 1e-9).
    max_step : float
        Largest adaptive step, s (blocks may lower it, e.g. a delay).
    output_interval : float or "steps"
        Log every ``output_interval`` s (adaptive: interpolated by the
        solver's dense output; fixed step: a multiple of ``dt``).
        ``"steps"`` (or ``0``) logs every accepted step, overriding the
        diagram's ``output_interval`` and ``output_times``; ``None`` (the
        default) keeps the diagram's choice, else every step.
    output_times : sequence of float
        Log exactly at these times, s (sorted and deduplicated; each within
        ``[t0, t_final]``). Between accepted steps the values come from the
        solver's dense output; a fixed-step solver takes the step again up to
        the requested time, so any time is allowed there too. Giving it
        overrides the diagram's ``output_interval`` (and vice versa); both at
        once is an error.
    log_states : bool
        Also record the continuous states (default True).
    zero_crossings : bool
        Locate zero crossings of discontinuous blocks (default True): the
        solver stops where a saturation, relay, switch or limit changes
        branch and restarts there. ``False`` switches at the first accepted
        step past the crossing (faster, first order there; the result's
        ``warnings`` say so).
    backend : {"auto", "interpreted", "python", "numba"}
        Who evaluates the plan (default ``"auto"``): ``"interpreted"`` calls
        every block's methods (the reference); ``"python"`` runs the plan's
        generated module; ``"numba"`` the same module compiled by numba
        (``pip install 'blocksim[fast]'``), cached on disk. ``"auto"`` picks
        numba for long runs when it is installed and every block has a
        kernel, else python for runs of more than a few hundred steps, else
        interpreted. Every back end gives the same numbers to round-off; the
        result's ``stats["backend"]`` says which one ran (see
        ``docs/backends.md``).
    progress : callable, optional
        ``progress(t, t_final)`` is called every 256 accepted steps and once
        at the end (for progress bars).
    fuse : bool
        Fold linear blocks into fused matrix products (default True).
    limits : blocksim.limits.Limits or dict, optional
        Resource budgets of this run (a dict changes the ones in force by
        name, e.g. ``{"max_steps": 10**8}``); see :mod:`blocksim.limits`.
    algebraic_loops : {"error", "solve"}
        ``"error"`` (default) rejects an algebraic loop naming its cycles;
        ``"solve"`` solves every loop at every evaluation (a linear solve
        for fused linear loops, Newton's method otherwise).
    loop_rtol, loop_atol : float
        Tolerances of the Newton loops (default 1e-10 and 1e-12).
    loop_max_iter : int
        Most Newton iterations per evaluation (default 50).

    The loop options are compilation options: they cannot be given with a
    :class:`~blocksim.compile.plan.Plan` (compile it with them instead).

    Options not given come from ``diagram.simulation``.

    Returns
    -------
    Result

    Raises
    ------
    DiagramError
        The diagram is invalid (raised before anything runs).
    OptionError
        An option is invalid.
    SimulationError
        The run failed; ``err.result`` holds the result up to then.
    """
    from . import limits as _limits

    with _limits.using(limits):
        return _simulate(diagram, fuse, options)


def _simulate(diagram, fuse, options):
    from .compile.plan import Plan
    from .model import Diagram

    known = _OPTION_NAMES + _LOOP_NAMES
    for key in options:
        if key not in known:
            from .errors import did_you_mean
            raise OptionError(f"unknown option {key!r}" + did_you_mean(key, known))
    loop = {k: options.pop(k) for k in _LOOP_NAMES if k in options}
    if isinstance(diagram, (str, os.PathLike)):
        from .format.loader import load_file

        diagram = load_file(diagram)
    if isinstance(diagram, Diagram):
        defaults = diagram.simulation
        plan = compile_diagram(diagram, fuse=fuse, **loop)
    else:
        given = [k for k, v in loop.items() if v is not None]
        if given:
            raise OptionError(f"{given[0]} is a compilation option: pass it to "
                              f"compile_diagram, not with a compiled plan", param=given[0])
        if not isinstance(diagram, Plan):
            raise TypeError(f"simulate() takes a diagram file, a Diagram or a Plan, "
                            f"not {type(diagram).__name__}")
        plan = diagram
        defaults = plan.diagram.simulation
    return run(plan, simulation_options(plan.diagram, defaults, **options))


def simulation_options(diagram, defaults=None, **options):
    """The checked options of a run: ``options`` over the diagram's defaults.

    Parameters
    ----------
    diagram : Diagram
        Where the defaults and their file locations come from.
    defaults : dict, optional
        The default options (default: ``diagram.simulation``).
    **options
        As for :func:`simulate`; ``None`` values keep the default.

    Returns
    -------
    Options
        Validated (:meth:`Options.check` done).

    Raises
    ------
    OptionError
        An invalid option or combination. When the culprit came from the
        diagram file the error names its file and line; a fixed-step
        ``solver`` without ``dt`` is located at the file's ``solver``.
    """
    defaults = diagram.simulation if defaults is None else defaults
    merged = {k: v for k, v in defaults.items() if k in _OPTION_NAMES}
    given = {k: v for k, v in options.items() if v is not None}
    every_step = _means_every_step(given.get("output_interval"))
    if every_step:
        given.pop("output_interval")
        merged.pop("output_interval", None)
        merged.pop("output_times", None)
    if "output_times" in given:
        merged.pop("output_interval", None)
    if "output_interval" in given:
        merged.pop("output_times", None)
    merged.update(given)
    opts = Options(**merged)
    try:
        return opts.check()
    except OptionError as err:
        raise _located(err, diagram, given)


def _means_every_step(value):
    """Whether an ``output_interval`` value asks for every accepted step."""
    if isinstance(value, str):
        return value == "steps"
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and value == 0)


def _located(err, diagram, given):
    """Point an option error at the diagram file's line that set the option.

    A fixed-step solver without ``dt`` is located at the file's ``solver``.
    """
    where = diagram.where
    key = err.param
    if key == "dt" and "dt" not in given and "solver" not in given:
        key = "solver"
    if key is not None and key not in given and ("simulation", key) in where:
        from .errors import location_fields

        err.located(**location_fields(where[("simulation", key)]))
    return err
