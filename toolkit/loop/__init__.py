"""Stage 2, the sampled closed loop: exact sampling of each element, the CasADi graph of the loop,
the compile cache, :class:`Problem` (the cost J and its gradient) and closed-loop stability.

Imports only :mod:`toolkit.plants`.
"""
