"""The command line (``python -m toolkit``) and the argument checks shared by the study scripts.

A user of the public API like any other.
"""
