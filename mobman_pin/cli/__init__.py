"""The command line ``mobman`` (:func:`mobman_pin.cli.main.main`), ``mobman reproduce``
(:mod:`~mobman_pin.cli.reproduce`) and ``mobman describe`` (:mod:`~mobman_pin.cli.describe`)."""
