"""Stage 5, studies: the one study runner (units, executor, atomic store, resume, progress) and
the study definitions.

Imports only upstream stages.
"""
