"""The command line ``mobman`` and its sub-commands.

:func:`mobman_pin.cli.main.main` is ``mobman``; ``mobman reproduce`` is in
:mod:`~mobman_pin.cli.reproduce` and ``mobman describe`` in :mod:`~mobman_pin.cli.describe`.
"""
