"""Command-line front end of blocksim (installed as ``blocksim_cli``)."""
