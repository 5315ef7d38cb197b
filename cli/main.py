"""``blocksim`` command: argument parsing, dispatch, error reporting, exit codes.

Exit codes (see ``docs/cli.md``):

===  ==========================================================================
0    success (``check``: the diagram is valid)
1    the diagram or the run failed: invalid or missing file, unknown variant or
     parameter, algebraic loop, simulation error, missing program or package
2    usage error: bad flag or value, invalid simulation option (unknown
     solver, ``dt <= 0``, ...), unknown block type in ``blocks TYPE``
3    internal error: an unexpected exception (a bug; rerun with ``--debug``)
130  interrupted (Ctrl-C)
===  ==========================================================================

No traceback is printed unless ``--debug`` is given.
"""

from __future__ import annotations

import argparse
import os
import sys

from .common import (EXIT_ERROR, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_USAGE, CLIError,
                     UsageError)

__all__ = ["main", "build_parser"]

EPILOG = """\
examples:
  blocksim run diagrams/lag.yaml -o out.csv --plot out.png
  blocksim sweep diagrams/rohrs.yaml --vary theta=-3:0:31 -o rohrs.csv
  blocksim check diagrams/lag.yaml
  blocksim graph diagrams/lag.yaml -o lag.svg
  blocksim blocks TransferFunction
  blocksim linearize diagrams/rohrs.yaml --loop controller.u --trim --bode loop.png
  blocksim schema > blocksim.schema.json

exit status: 0 success; 1 diagram or simulation error; 2 usage error;
3 internal error (rerun with --debug and report it).
Run 'blocksim COMMAND --help' for the options of a command.
"""

SCHEMA_EPILOG = """\
example:
  blocksim schema > blocksim.schema.json

Point your editor's YAML language server at the file, e.g. with a first line
'# yaml-language-server: $schema=blocksim.schema.json' in a diagram.
"""


def build_parser():
    """The argument parser of every command."""
    import blocksim

    from . import blocks, check, graph, linearize, run, sweep

    common = argparse.ArgumentParser(add_help=False)
    g = common.add_argument_group("general")
    g.add_argument("-q", "--quiet", action="store_true",
                   help="print nothing but errors (no summary, no progress bar)")
    g.add_argument("--debug", action="store_true",
                   help="show the Python traceback of an error")

    parser = argparse.ArgumentParser(
        prog="blocksim", description="Simulate block diagrams of dynamic systems written "
                                     "in YAML.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"blocksim {blocksim.__version__}")
    parser.set_defaults(command=None)
    sub = parser.add_subparsers(title="commands", metavar="COMMAND")
    run.add_parser(sub, [common])
    sweep.add_parser(sub, [common])
    check.add_parser(sub, [common])
    graph.add_parser(sub, [common])
    blocks.add_parser(sub, [common])
    linearize.add_parser(sub, [common])
    p = sub.add_parser("schema", parents=[common], help="print the JSON schema of the format",
                       description="Print the JSON Schema of the diagram file format.",
                       epilog=SCHEMA_EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.set_defaults(command=_schema)
    return parser


def _schema(args):
    import json

    from blocksim.format.schema import schema

    sys.stdout.write(json.dumps(schema(), indent=2, sort_keys=False) + "\n")
    sys.stdout.flush()
    return 0


def _error(prog, message):
    print(f"{prog}: error: {message}", file=sys.stderr)


def main(argv=None):
    """Entry point of the ``blocksim`` console script; returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    if args.command is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    debug = args.debug
    prog = "blocksim"
    try:
        with _limits(args), _warnings_as_lines(prog):
            return args.command(args)
    except KeyboardInterrupt:
        if debug:
            import traceback
            traceback.print_exc()
        _error(prog, "interrupted; no output written")
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # The reader went away (blocksim ... | head): stop quietly.
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 141
    except UsageError as err:
        _traceback(debug)
        _error(prog, err.message)
        return EXIT_USAGE
    except CLIError as err:
        _traceback(debug)
        _error(prog, err.message)
        return err.code
    except Exception as err:  # noqa: BLE001 - the last line of defence
        from blocksim.errors import BlocksimError, OptionError

        _traceback(debug)
        if isinstance(err, OptionError):
            # An option from the command line is a usage error; one from the
            # file's simulation section (located in the file) is the diagram's.
            _error(prog, str(err))
            return EXIT_USAGE if err.file is None else EXIT_ERROR
        if isinstance(err, BlocksimError):
            if err.file is None and getattr(args, "file", None):
                err.located(file=args.file)
            _error(prog, str(err))
            return EXIT_ERROR
        text = f"{type(err).__name__}: {err}" if str(err) else type(err).__name__
        _error(prog, f"internal error: {text}")
        if not debug:
            print(f"{prog}: this is a bug in blocksim; rerun with --debug for the traceback "
                  f"and report it", file=sys.stderr)
        return EXIT_INTERNAL


def _limits(args):
    """The ``--limit NAME=VALUE`` budgets in force for the command."""
    import blocksim.limits as limits
    from blocksim.errors import OptionError

    changes = {}
    for item in getattr(args, "limit", None) or ():
        try:
            name, value = limits.parse_assignment(item)
        except OptionError as err:
            raise UsageError(err.message) from None
        changes[name] = value
    return limits.using(**changes)


class _warnings_as_lines:
    """Python warnings shown as one ``prog: warning: ...`` line each, once.

    A warning never reaches the user raw (with a source line); numerical
    ones the engine already reports as a non-finite value are not repeated.
    """

    def __init__(self, prog):
        self.prog = prog
        self.seen = set()

    def show(self, message, category, filename, lineno, file=None, line=None):
        text = str(message).strip().splitlines()[0] if str(message).strip() else \
            category.__name__
        if text in self.seen:
            return
        self.seen.add(text)
        print(f"{self.prog}: warning: {text[:200]}", file=sys.stderr)

    def __enter__(self):
        import warnings

        self._ctx = warnings.catch_warnings()
        self._ctx.__enter__()
        warnings.showwarning = self.show
        return self

    def __exit__(self, *exc):
        return self._ctx.__exit__(*exc)


def _traceback(debug):
    if debug:
        import traceback
        traceback.print_exc()


if __name__ == "__main__":
    sys.exit(main())
