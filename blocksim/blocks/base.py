"""The block contract and the registry of block types.

A block *describes* a dynamic system; it holds no simulation state. The
compiled plan owns the state vector, the signal buffer and each block's
per-run ``work`` memory (see :meth:`Block.start`), like Drake's split of
System and Context. What :meth:`Block.configure` fixes (widths, number of
states, a model sized from them) describes the block *in its diagram*: an
instance belongs to one diagram (:meth:`Diagram.add` refuses an instance of
another one; :meth:`Block.copy` makes a fresh one), and a plan checks when
its context is made that no block was configured again since it was compiled.
An ensemble's runs each have their own instances; the per-run values that a
batched call needs live in the batched ``work`` (:meth:`Block.start_batch`),
held by the context.

Life of a block
---------------
1. ``Block(**params)`` checks the parameters (:class:`ParameterError` names
   the offending parameter) and declares its ports with
   :meth:`Block.declare_ports`. A width of ``None`` means "inherited":
   resolved from what is connected.
2. :meth:`Block.output_widths` is asked, possibly several times with partial
   knowledge, to propagate widths through the diagram; :meth:`Block.configure`
   then receives the final widths, checks them, and fixes the number of
   continuous states and their initial value.
3. At run time the plan calls, with ``x`` the block's slice of the global
   state vector, ``u`` a tuple of input arrays (one per input port, in
   declaration order) and ``y`` a tuple of output arrays to fill in place:

   - :meth:`output` ``(t, x, u, y, work)``: outputs at time ``t``;
   - :meth:`derivative` ``(t, x, u, dx, work)``: ``dx = dx/dt`` in place;
   - :meth:`on_sample` ``(t, tick, u, work)``: a sample hit of a discrete
     block, called in sorted order just before :meth:`output` (inputs with
     direct feedthrough are current);
   - :meth:`on_update` ``(t, tick, u, work)``: after every output of the
     sample hit is known (discrete state update ``x[k+1] = f(x[k], u[k])``);
   - :meth:`on_step` ``(t, x, u, work)``: after every accepted solver step,
     with all signals at ``t`` known (delay buffers).

Discontinuities (zero crossings)
--------------------------------
A block whose output or derivative switches between branches (a *mode*:
saturated or not, relay on or off, integrator held at a limit) keeps its mode
in ``work`` and declares ``n_witnesses > 0`` witness functions:

- :meth:`witness` ``(t, x, u, work, w)`` writes into ``w`` values that are
  continuous in time while the mode is fixed; witness ``i`` is *active* when
  ``w[i] > 0``. A change of activity is a zero crossing.
- :meth:`update_mode` ``(t, x, u, work)`` picks the mode from the current
  inputs and states. It is called at the start, at every breakpoint and
  sample hit, at every located crossing and at every accepted point where a
  witness changed activity in a direction it ignores, with every input
  current; the outputs are then computed
  again until they settle. It may reset the block's own states in place (an
  event) and says so.

Between those calls the mode is locked: every stage of every solver sees the
same branch. The engine locates each crossing on the step and restarts the
solver there, so a switch costs no order of accuracy. Crossings in both
directions are located (a block must see each to keep its memory right);
``witness_directions`` (``+1``: inactive -> active, ``-1``: active ->
inactive, ``0``: both) says which ones are events worth logging (a reset on a
falling edge logs only those).
``witness_exact`` marks the witnesses whose crossing is only the block's
rule on the step (a rate limiter starts limiting where the input's mean slope
over the step reaches the rate, a backlash releases where the input comes back
past its value at the last step: the instant of the slope itself is not seen);
the run reports those switches as not located. What else a block cannot
guarantee it says through :meth:`Block.run_notes`, which the run's summary
prints (a delay extrapolating past its newest accepted point).

Batches (ensembles)
-------------------
An ensemble runs ``M`` parameter sets of one diagram through one plan (see
:mod:`blocksim.compile.batch`). A block class with ``batched = True``
computes all ``M`` runs in one call of each runtime method: ``x`` is then
``(M, n_states)``, every ``u[i]`` and ``y[i]`` is ``(M, width)``, ``dx`` is
``(M, n_states)``, the witness array ``w`` is ``(M, n_witnesses)`` and
``work`` comes from :meth:`start_batch`; row ``m`` must be what the single
run of ``runs[m]`` computes (a scalar fast path must check ``u[0].ndim``).
Parameters named in ``batch_varying`` may differ between the runs of one
call (their per-run values live in the batched ``work``, or, for an initial
state ``x0``, in the batch's states); runs that differ in any other
parameter, or that :meth:`Block.batch_compatible` refuses, are called one by
one, as are blocks without a batched form. Step bounds
(:meth:`max_step_after`) return one bound for the batch, and
:meth:`update_mode` may return a per-run boolean array; where it returns
``"reset"``, the batched ``work``'s ``reset_runs`` names the runs it reset (all of
them where it has none).

A block whose dynamics are linear and time-invariant returns its matrices
from :meth:`linear_model`; the compiler may then fuse it with its linear
neighbours into one matrix product. Its :meth:`output` and
:meth:`derivative` must still work (the unfused reference path).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..errors import DiagramError, ParameterError, did_you_mean, excerpt
from ..values import check_param

__all__ = [
    "Param",
    "UNEXPECTED_ERRORS",
    "LinearModel",
    "Block",
    "register",
    "block_types",
    "get_block_type",
    "port_offsets",
    "run_rows",
    "REQUIRED",
]


class _Required:
    def __repr__(self):
        return "REQUIRED"


REQUIRED = _Required()
"""Sentinel default of a parameter that must be given."""


@dataclass(frozen=True)
class Param:
    """Declaration of one block parameter.

    Parameters
    ----------
    name : str
        Parameter name as written in YAML and Python.
    default : object
        Default value, or :data:`REQUIRED`.
    doc : str
        One line: meaning, unit and shape.
    kind : str
        ``"number"``, ``"vector"``, ``"matrix"``, ``"int"``, ``"str"``,
        ``"bool"``, ``"expr"`` (a safe expression source evaluated at run
        time), ``"constants"`` (a name -> value mapping evaluated at load),
        ``"path"`` (a file, resolved relative to the diagram file by the
        loader), ``"callable"`` or ``"any"``; used by the loader, the
        documentation and the JSON schema, and by the checks of
        :func:`blocksim.values.check_param` that every value passes first.
    allow_inf : bool
        ``+-inf`` is a valid value (a limit meaning "none"); implied by an
        infinite default. Otherwise a numeric parameter must be finite.
    """

    name: str
    default: Any = REQUIRED
    doc: str = ""
    kind: str = "any"
    allow_inf: bool = False

    @property
    def required(self):
        return self.default is REQUIRED


@dataclass
class LinearModel:
    """Matrices of a linear time-invariant block.

    ``x' = A x + B u``, ``y = C x + D u``, where ``u`` stacks the input ports
    and ``y`` stacks the output ports in declaration order. Shapes:
    ``A (n, n)``, ``B (n, m)``, ``C (p, n)``, ``D (p, m)``.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray

    def __post_init__(self):
        self.A = np.atleast_2d(np.asarray(self.A, dtype=float))
        self.B = np.asarray(self.B, dtype=float)
        self.C = np.asarray(self.C, dtype=float)
        self.D = np.asarray(self.D, dtype=float)


def run_rows(runs, name, width):
    """Attribute ``name`` of each run's block (a scalar or a vector of ``width``)
    broadcast to ``width``: the runs' rows of a batched ``work``, shape ``(M, width)``.

    Parameters
    ----------
    runs : list of Block
        The configured instances, one per run (see :meth:`Block.start_batch`).
    name : str
        The attribute.
    width : int
        Elements per run.

    Returns
    -------
    ndarray of float, shape (M, width)
    """
    return np.array([np.broadcast_to(getattr(r, name), (width,)) for r in runs], dtype=float)


_REGISTRY: dict[str, type] = {}


def register(cls):
    """Class decorator: add a block class to the registry under its name.

    Parameters
    ----------
    cls : type
        A :class:`Block` subclass. Its type name is ``cls.type_name`` when
        set on the class itself, else the class name.

    Returns
    -------
    type
        ``cls``, with ``type_name`` set.

    Raises
    ------
    ValueError
        Another class is already registered under that name.
    """
    name = cls.__dict__.get("type_name", cls.__name__)
    if name in _REGISTRY and _REGISTRY[name] is not cls:
        raise ValueError(f"block type {name!r} registered twice")
    cls.type_name = name
    _REGISTRY[name] = cls
    return cls


_LIBRARY_LOADED = False

#: Exceptions a block's checks may leak on a value they did not foresee; turned
#: into a :class:`ParameterError` of the block (see :meth:`Block.__init__`).
UNEXPECTED_ERRORS = (ArithmeticError, LookupError, ValueError, TypeError, MemoryError,
               np.linalg.LinAlgError)


def _load_library():
    # Importing the family modules runs their @register decorators.
    global _LIBRARY_LOADED
    from . import library  # noqa: F401
    _LIBRARY_LOADED = True


def block_types():
    """All registered block types, as a dict sorted by type name."""
    _load_library()
    return dict(sorted(_REGISTRY.items()))


def get_block_type(name):
    """The block class registered as ``name``.

    Raises
    ------
    DiagramError
        Unknown type, with a did-you-mean suggestion.
    """
    if name in _REGISTRY and _LIBRARY_LOADED:
        return _REGISTRY[name]
    types = block_types()
    try:
        return types[name]
    except KeyError:
        raise DiagramError(f"unknown block type {name!r}" + did_you_mean(name, types)) from None


def port_offsets(ports):
    """Where each port's elements sit in the stacked vector of its ports.

    The rows of :class:`LinearModel` ``C`` and ``D`` stack the output ports
    in declaration order, the columns of ``B`` and ``D`` the input ports.

    Parameters
    ----------
    ports : dict of str to int or None
        Port name -> width, in declaration order (``Block.inputs`` or
        ``Block.outputs``); an unresolved width (``None``) counts as 0.

    Returns
    -------
    dict of str to (int, int)
        Port name -> ``(start, stop)``: its elements are
        ``stacked[start:stop]``.

    Examples
    --------
    >>> port_offsets({"a": 2, "b": 1, "c": 3})
    {'a': (0, 2), 'b': (2, 3), 'c': (3, 6)}
    """
    offsets, k = {}, 0
    for name, w in ports.items():
        offsets[name] = (k, k + (w or 0))
        k += w or 0
    return offsets


class Block:
    """Base class of every block type. See the module docstring.

    Subclasses set ``parameters`` (a tuple of :class:`Param`), implement
    :meth:`setup` to check parameters and declare ports, and the runtime
    methods they need.

    Parameters
    ----------
    **params
        Values of the declared :attr:`parameters`, by name; those left out
        take their default.

    Raises
    ------
    ParameterError
        An unknown parameter (with a did-you-mean hint), a missing required
        one, or a value :meth:`setup` refuses.

    Attributes
    ----------
    params : dict
        Parameter values after defaults were filled in.
    inputs, outputs : dict of str to int or None
        Port name -> width, in declaration order; ``None`` until resolved.
    declared_inputs, declared_outputs : dict of str to int or None
        The widths as declared by :meth:`setup`, before resolution.
    n_states : int
        Number of continuous states.
    x0 : ndarray, shape (n_states,)
        Initial continuous state.
    sample_time : tuple of (float, float) or None
        ``(period, offset)`` in seconds for a discrete block.
    max_step : float or None
        Largest solver step this block tolerates (e.g. a transport delay).
    """

    type_name: ClassVar[str] = "Block"
    parameters: ClassVar[tuple] = ()
    #: Outputs depend on nothing (no inputs, states or time): evaluated once
    #: per run. A block may set it on the instance from its parameters; the
    #: interpreted context honours that, the generated modules only the type's
    #: value (their source depends on the plan's structure, never on values).
    constant_output: bool = False
    #: The outputs are a function of the time, the parameters and the block's
    #: memory alone (a Sine, a Step, a transport Delay: no input feeds an output
    #: directly, no states, modes or sample hits). Between two changes of the
    #: memory (an accepted point's ``on_step``) they are the same at the same
    #: time, so the numba loop evaluates them once per distinct stage time.
    outputs_of_time: ClassVar[bool] = False
    #: The signals connected to this block's inputs are logged (a scope).
    logs_inputs: ClassVar[bool] = False
    #: Transport delay ``tau`` in s when the output is the input delayed by
    #: ``tau`` (a discontinuity of the input at ``t`` reappears at ``t + tau``);
    #: ``None`` otherwise.
    transport_delay = None
    #: The mode is a function of the inputs alone (a saturation, not a relay):
    #: with zero-crossing location off it is chosen at every evaluation.
    memoryless_modes: ClassVar[bool] = False
    #: :meth:`update_mode` changes nothing while no witness has changed its
    #: activity since the last mode update (every witness says "this mode" or
    #: "a switch is due"): the generated fixed-step loop then passes sample
    #: hits and breakpoints without calling it.
    modes_follow_witnesses: ClassVar[bool] = False
    #: Helper functions the block's kernels call: name -> ``"module:function"``
    #: (plain functions over arrays; the numba back end jits them).
    kernel_functions: ClassVar[dict] = {}
    #: Number of witness functions (zero crossings); see the module docstring.
    n_witnesses: int = 0
    #: ``None`` (every crossing is an event) or an int array of ``n_witnesses``
    #: directions of the crossings logged as events: ``+1`` inactive -> active,
    #: ``-1`` the reverse, ``0`` both. Every crossing is located either way.
    witness_directions = None
    #: ``None`` (every witness locates its switch) or a bool array of
    #: ``n_witnesses``: False where a crossing is the block's own rule on the
    #: step, not the instant of the switch it stands for (which depends on what
    #: the block does not see, e.g. an input's slope). Such crossings are still
    #: located and switched at, and counted in the run's summary as not located.
    witness_exact = None

    #: The runtime methods also compute a batch of runs at once (see "Batches").
    batched: ClassVar[bool] = False
    #: Parameters that may differ between the runs of one batched call.
    batch_varying: ClassVar[tuple] = ()

    def __init__(self, **params):
        declared = {p.name: p for p in self.parameters}
        for key in params:
            if key not in declared:
                raise ParameterError(
                    f"unknown parameter of {self.type_name}" + did_you_mean(key, declared),
                    param=key)
        values = {}
        self.param_elements = 0
        for p in self.parameters:
            if p.name in params:
                values[p.name], count = check_param(p, params[p.name])
                self.param_elements += count
            elif p.required:
                raise ParameterError(f"{self.type_name} needs this parameter ({p.doc})",
                                     param=p.name)
            else:
                values[p.name] = p.default
        self.params = values
        #: The :class:`~blocksim.model.Diagram` this instance was added to (or None).
        self.owner = None
        self.declare_ports()
        self.n_states = 0
        self.x0 = np.zeros(0)
        self.sample_time = None
        self.max_step = None
        self._feedthrough: set | None = None
        self._derived_feedthrough = None
        try:
            self.setup()
        except DiagramError:
            raise
        except UNEXPECTED_ERRORS as exc:
            # a safety net: a value the block's own checks missed is still refused
            # as a parameter error of this block, never an internal error
            raise ParameterError(f"invalid parameters for {self.type_name} "
                                 f"({type(exc).__name__}: {excerpt(str(exc), 120)})") from exc

    def copy(self):
        """A fresh, unconfigured instance with the same parameters (for another diagram).

        Returns
        -------
        Block
        """
        return type(self)(**self.params)

    # -- description -------------------------------------------------------
    def setup(self):
        """Check ``self.params`` and declare ports. Override."""

    def declare_ports(self, inputs=(), outputs=()):
        """Declare the input and output ports, in order.

        Parameters
        ----------
        inputs, outputs : dict of str to int or None, or sequence of str
            Port name -> width (``None``: inherited, resolved from the
            connections), or port names alone (all inherited).
        """
        self.declared_inputs = (dict(inputs) if isinstance(inputs, dict)
                                else {n: None for n in inputs})
        self.declared_outputs = (dict(outputs) if isinstance(outputs, dict)
                                 else {n: None for n in outputs})
        self.inputs = dict(self.declared_inputs)
        self.outputs = dict(self.declared_outputs)

    def set_feedthrough(self, pairs):
        """Declare which ``(input, output)`` pairs have direct feedthrough.

        Parameters
        ----------
        pairs : iterable of (str, str)
            ``(input port, output port)`` pairs whose output at ``t`` depends
            on the input at ``t``; every other pair has none.
        """
        self._feedthrough = {tuple(p) for p in pairs}

    def feedthrough(self):
        """Set of ``(input, output)`` port pairs with direct feedthrough.

        Default: the pairs given to :meth:`set_feedthrough`; else derived
        from the ``D`` matrix of :meth:`linear_model`; else every pair.
        """
        if self._feedthrough is not None:
            return set(self._feedthrough)
        # derived once per set of port widths (the compiler asks for each block
        # several times; a linear model is built to answer)
        key = (tuple(self.inputs.items()), tuple(self.outputs.items()))
        memo = self._derived_feedthrough
        if memo is None or memo[0] != key:
            memo = self._derived_feedthrough = (key, frozenset(self._derive_feedthrough()))
        return set(memo[1])

    def _derive_feedthrough(self):
        lin = self.linear_model()
        if lin is not None:
            pairs = set()
            ri = port_offsets(self.outputs)
            ci = port_offsets(self.inputs)
            used = np.asarray(lin.D) != 0
            for o, (r0, r1) in ri.items():
                cols = used[r0:r1].any(axis=0) if r1 > r0 else np.zeros(used.shape[1], bool)
                # one pass over the columns for all input ports (a Sum of 10^5 inputs)
                hit = np.concatenate([[0], np.cumsum(cols, dtype=np.int64)])
                for i, (c0, c1) in ci.items():
                    if hit[c1] > hit[c0]:
                        pairs.add((i, o))
            return pairs
        return {(i, o) for i in self.inputs for o in self.outputs}

    def output_widths(self, in_widths):
        """Output widths given the input widths known so far.

        Parameters
        ----------
        in_widths : dict of str to int or None
            Width of the signal connected to each input, ``None`` if unknown.

        Returns
        -------
        dict of str to int or None
            Default: the declared widths; an undeclared (``None``) output
            takes the width of the first input when all known inputs agree.
        """
        known = [w for w in in_widths.values() if w is not None]
        inherited = known[0] if known and len(set(known)) == 1 else None
        return {name: (w if w is not None else inherited)
                for name, w in self.declared_outputs.items()}

    def expected_input_widths(self):
        """Declared input widths (``None`` accepts any width)."""
        return dict(self.declared_inputs)

    def configure(self, in_widths, out_widths):
        """Receive the final port widths; check them, size the states.

        Override to check widths (raise :class:`DiagramError` with ``port=``)
        or to size states from them. Called once by the compiler.

        Parameters
        ----------
        in_widths, out_widths : dict of str to int
            Final width of every input and output port.
        """
        self.inputs = dict(in_widths)
        self.outputs = dict(out_widths)
        self._derived_feedthrough = None

    def linear_model(self):
        """:class:`LinearModel` of an LTI block, or ``None`` (the default)."""
        return None

    def breakpoints(self, t0, t_final):
        """Times in ``(t0, t_final]`` where this block's output jumps.

        The solver lands exactly on each and restarts there. Default: none.

        Parameters
        ----------
        t0, t_final : float
            Start and end of the run, s.

        Returns
        -------
        iterable of float
            The jump times, s.
        """
        return ()

    # -- run time -----------------------------------------------------------
    def start(self, t0):
        """Fresh per-run memory (``work``) handed to the runtime methods.

        Parameters
        ----------
        t0 : float
            Start time of the run, s.

        Returns
        -------
        object
            The ``work`` argument of every runtime call of this run; default
            ``None``.
        """
        return None

    def start_batch(self, t0, runs):
        """Per-run memory of ``M`` runs computed at once (``batched`` blocks).

        Parameters
        ----------
        t0 : float
            Start time, s.
        runs : list of Block
            The ``M`` configured instances of this block, one per run (this
            block is ``runs[0]``); they differ at most in the parameters of
            ``batch_varying``.

        Returns
        -------
        object
            The ``work`` of the batched runtime calls. Default: ``start(t0)``
            of a block without per-run memory (``None``).
        """
        if self.has_hook("start"):
            raise NotImplementedError(f"{self.type_name} has per-run memory: it must "
                                      "define start_batch to be batched")
        return self.start(t0)

    def batch_compatible(self, runs):
        """Whether ``M`` runs of this block can be computed in one batched call.

        A block says False where a varying parameter changes more than values its
        batched form takes per run (an expression constant that is a scalar in one
        run and a vector in another): the runs are then called one by one.

        Parameters
        ----------
        runs : list of Block
            The ``M`` configured instances, one per run (this block is
            ``runs[0]``); they differ at most in the parameters of
            ``batch_varying``.

        Returns
        -------
        bool
            Default True.
        """
        return True

    def output(self, t, x, u, y, work):
        """Write the outputs at time ``t`` into the arrays of ``y``.

        Parameters
        ----------
        t : float
            Time, s.
        x : ndarray, shape (n_states,)
            This block's continuous state (read only).
        u : tuple of ndarray
            One array per input port, in declaration order (read only).
        y : tuple of ndarray
            One array per output port, in declaration order: fill in place.
        work : object
            The per-run memory from :meth:`start`.
        """

    def derivative(self, t, x, u, dx, work):
        """Write the state derivative into ``dx``.

        Parameters
        ----------
        t : float
            Time, s.
        x : ndarray, shape (n_states,)
            This block's continuous state (read only).
        u : tuple of ndarray
            One array per input port (read only).
        dx : ndarray, shape (n_states,)
            Receives ``dx/dt`` (state units per second), in place.
        work : object
            The per-run memory from :meth:`start`.
        """

    def on_sample(self, t, tick, u, work):
        """Sample hit number ``tick`` of a discrete block, before its output.

        Parameters
        ----------
        t : float
            Time of the hit, ``offset + tick * period``, s.
        tick : int
            Number of the hit.
        u : tuple of ndarray
            One array per input port; current for inputs with direct
            feedthrough.
        work : object
            The per-run memory from :meth:`start`.
        """

    def on_update(self, t, tick, u, work):
        """Discrete state update after all outputs of the sample hit.

        Parameters
        ----------
        t : float
            Time of the hit, s.
        tick : int
            Number of the hit.
        u : tuple of ndarray
            One array per input port, all current.
        work : object
            The per-run memory from :meth:`start`.
        """

    def on_step(self, t, x, u, work):
        """Called after each accepted solver step (e.g. delay buffers).

        Parameters
        ----------
        t : float
            Time reached by the step, s.
        x : ndarray, shape (n_states,)
            This block's continuous state at ``t``.
        u : tuple of ndarray
            One array per input port, all current at ``t``.
        work : object
            The per-run memory from :meth:`start`.
        """

    def max_step_after(self, t, work, rtol, atol):
        """Largest next step (s) this block's accuracy allows, after a step at ``t``.

        Asked after every accepted step of an adaptive solver (e.g. a delay
        whose history must resolve its input to ``rtol``/``atol``). Default:
        no bound (``inf``).

        Parameters
        ----------
        t : float
            Time of the accepted point, s.
        work : object
            The block's per-run memory.
        rtol, atol : float
            The run's tolerances.

        Returns
        -------
        float
            The bound in s (``inf``: none).
        """
        return math.inf

    def witness(self, t, x, u, work, w):
        """Write the ``n_witnesses`` witness values at ``t`` into ``w``.

        Witness ``i`` is active when ``w[i] > 0``; with the mode locked it
        must be continuous in ``t`` (the engine locates where its activity
        changes by root finding).

        Parameters
        ----------
        t : float
            Time, s.
        x : ndarray, shape (n_states,)
            The block's states.
        u : tuple of ndarray
            The inputs, one array per input port.
        work : object
            The block's per-run memory (holds the mode).
        w : ndarray, shape (n_witnesses,)
            Filled in place.
        """

    def output_unlocked(self, t, x, u, y, work):
        """Outputs with the branch chosen from the inputs at this evaluation.

        Used instead of :meth:`output` when zero-crossing location is off, for
        blocks with ``memoryless_modes`` and blocks that override it (see
        :meth:`unlocked_outputs`). The mode the witnesses read stays
        the one chosen at the last accepted point, so that a switch between
        two accepted points shows there as a witness changing activity (and
        is counted and reported). Default: :meth:`update_mode`, then
        :meth:`output`, then the arrays of :meth:`mode_arrays` put back; a
        block may override it with a direct formula.

        Parameters
        ----------
        t : float
            Time, s.
        x : ndarray, shape (n_states,)
            The block's states.
        u : tuple of ndarray
            The inputs, one array per input port.
        y : tuple of ndarray
            The outputs, filled in place.
        work : object
            The block's per-run memory.
        """
        modes = self.mode_arrays(work)
        kept = [m.copy() for m in modes]
        self.update_mode(t, x, u, work)
        self.output(t, x, u, y, work)
        for m, k in zip(modes, kept):
            m[...] = k

    def run_notes(self, work):
        """What the run's summary says of this block's run: where its answer is
        only approximate (a list of sentences; none by default).

        Parameters
        ----------
        work : object
            The block's per-run memory at the end of the run.

        Returns
        -------
        list of str
        """
        return []

    def unlocked_outputs(self):
        """Whether with zero-crossing location off :meth:`output_unlocked` computes
        the outputs: blocks with ``memoryless_modes``, and blocks that define it
        (a rule over the accepted steps, as a rate limiter's).

        Returns
        -------
        bool
        """
        return self.memoryless_modes or self.has_hook("output_unlocked")

    def mode_arrays(self, work):
        """The arrays of ``work`` that :meth:`update_mode` writes: the block's mode.

        Parameters
        ----------
        work : object
            The block's per-run memory.

        Returns
        -------
        tuple of ndarray
            Default: ``(work.m,)``, the array of a
            :class:`~blocksim.blocks.modes.Modes`.
        """
        return (work.m,)

    def update_mode(self, t, x, u, work):
        """Choose the mode at an accepted point.

        Parameters
        ----------
        t : float
            Time, s.
        x : ndarray, shape (n_states,)
            The block's states; may be reset in place.
        u : tuple of ndarray
            The inputs, all current.
        work : object
            The block's per-run memory (holds the mode).

        Inputs ``u`` and states ``x`` are current at ``t`` (just past a
        located crossing). After the call every witness must be inactive
        unless the new mode is the one its activity stands for. It may be
        called several times at one instant (until the signals settle) and
        must then change nothing more.

        Returns
        -------
        False, True or "reset"
            ``True``: ``x`` was adjusted (e.g. set exactly onto a limit);
            ``"reset"``: an event reset ``x`` (a state jump). The solver
            restarts after either.
        """
        return False

    def kernel(self, k):
        """Write this block's pass ``k.what`` as code for the generated back ends.

        ``k`` is a :class:`~blocksim.compile.codegen.KernelWriter`: the block
        appends statements with ``k.line`` over scalar sources — inputs
        ``k.u(port, i)``, states ``k.x(i)``, the time ``k.t``, locked modes
        ``k.mode(i)``, parameters ``k.param(value)`` (values go into the
        run's parameter vector, never into the source) and, for the numba
        dialect, the arrays of :meth:`kernel_pack` (``k.memory(i)``) — assigning
        outputs ``k.y(port, i)``, derivatives ``k.dx(i)`` or witnesses
        ``k.w(i)``. The code may use ``math`` and the functions named in
        :attr:`kernel_functions`; it must depend only on the block's structure
        (widths, which branch of the contract), never on parameter values, and
        compute exactly what :meth:`output`, :meth:`derivative`,
        :meth:`witness` and (pass ``"step"``, numba only) :meth:`on_step`
        compute (``k.locked`` False: what :meth:`output_unlocked` computes).
        Passes ``"sample"`` and ``"update"`` (numba only) compute what
        :meth:`on_sample` and :meth:`on_update` compute, the hit's number
        being ``k.tick``; without them a plan with sample hits runs on numba
        with its loop stopping at every hit (the python back end calls the
        methods). Where the method raises (an input outside a table), the
        kernel writes NaN into the output instead and calls
        ``k.error_as_nan()``: the run then fails with the method's error.

        Parameters
        ----------
        k : KernelWriter
            The writer of the pass ``k.what`` (``"output"``, ``"derivative"``,
            ``"witness"``, ``"step"``, ``"sample"`` or ``"update"``).

        Returns
        -------
        bool
            False (the default): no kernel; the generated code calls the
            block's methods (python back end) or the plan stays off numba.
        """
        return False

    def kernel_pack(self, work, room):
        """The block's memory as arrays for its numba kernel (``k.memory(i)`` is item ``i``).

        Called before every call of the generated code; the kernels may change
        the arrays in place.

        Parameters
        ----------
        work : object
            The block's per-run memory (:meth:`start`).
        room : int
            Accepted points the call may add (a history makes room for them).

        Returns
        -------
        tuple of ndarray
            Always as many arrays, of the same dtypes and dimensions.
        """
        return ()

    def kernel_unpack(self, work, arrays):
        """Take back into ``work`` what the kernels changed in the packed ``arrays``.

        Parameters
        ----------
        work : object
            The block's per-run memory.
        arrays : tuple of ndarray
            What :meth:`kernel_pack` returned.
        """

    def first_tick(self, t0):
        """Number of the first sample hit at or after ``t0`` (discrete blocks).

        Hit ``k`` is at ``offset + k * period``; the run-time context counts
        from this tick, so a block's :meth:`start` can prepare the value held
        on ``[t0, first hit)``.

        Parameters
        ----------
        t0 : float
            Start time of the run, s.

        Returns
        -------
        int
            The smallest ``k >= 0`` with ``offset + k * period >= t0``.
        """
        period, offset = self.sample_time
        return max(0, int(math.ceil((t0 - offset) / period - 1e-9)))

    # Introspection used by the compiler to skip no-op hooks.
    def has_hook(self, name):
        """Whether this block overrides the runtime hook ``name``.

        Parameters
        ----------
        name : str
            A method of :class:`Block`, e.g. ``"on_step"``.

        Returns
        -------
        bool
        """
        return getattr(type(self), name) is not getattr(Block, name)

    # -- helpers for subclasses ---------------------------------------------
    def param_error(self, name, message):
        """A :class:`ParameterError` about parameter ``name``.

        Parameters
        ----------
        name : str
            The parameter.
        message : str
            What is wrong with its value.

        Returns
        -------
        ParameterError
            To be raised by the caller.
        """
        return ParameterError(message, param=name)
