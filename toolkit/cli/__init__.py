"""The command line (``python -m toolkit``), the study commands (:mod:`toolkit.cli.studies`:
``python -m toolkit study NAME``, ``studies/NAME.py``) and the argument checks they share.

A user of the public API like any other.
"""
