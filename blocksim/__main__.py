"""``python -m blocksim``: the same as the ``blocksim`` command."""

import sys

from blocksim_cli.main import main

sys.exit(main())
