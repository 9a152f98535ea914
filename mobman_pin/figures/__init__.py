"""Figures: the paper's Figures 2-10 from run folders (:mod:`~mobman_pin.figures.paper`).

Needs matplotlib (``pip install 'mobman-pin[figures]'``).
"""
