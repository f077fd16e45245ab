"""The subcommands of ``needle-gym`` (see :mod:`needle_gym.cli`).

Each module is a thin command line over the library: argparse, printing, plots and files. Each
has ``main(argv=None, prog=None) -> int``; with ``--json`` the last stdout line is one JSON object.
The work itself lives in :mod:`needle_gym.benchmark`, :mod:`needle_gym.paper` and
:mod:`needle_gym.validation`, with plain arguments, so that it can be called from Python.
"""
