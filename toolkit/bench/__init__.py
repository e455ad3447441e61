"""The speed benchmark (``python -m toolkit bench``): the compiled cost against the references
in :mod:`toolkit.testing`.
"""
