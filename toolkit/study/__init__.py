"""Stage 5, studies: the one study runner (units, executor, atomic store, resume, progress) and
the study definitions.

Imports only upstream stages.
"""

from .runner import load_results, run_study

__all__ = ["load_results", "run_study"]
