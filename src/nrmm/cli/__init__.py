"""The ``nrmm`` command line: one module per command group, registered in :mod:`nrmm.cli.main`."""
