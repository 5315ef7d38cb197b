"""``blocksim`` command: placeholder until the CLI issue lands."""

import sys


def main(argv=None):
    """Entry point of the ``blocksim`` console script; returns the exit code."""
    print("blocksim: command line not implemented yet", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
