"""Analyses of recorded runs (the ``analysis/`` room of the architecture): ``frf``, the
frequency response measured from an excitation run."""
