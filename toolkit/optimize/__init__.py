"""Stage 3, optimizers: the evolutionary algorithms (GA, ES, cultural algorithm), the
stability-guarded cost, the Ipopt polish and :func:`tune`.

Imports only :mod:`toolkit.plants` and :mod:`toolkit.loop`.
"""
