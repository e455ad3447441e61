"""The study commands: ``python -m toolkit study NAME [args]`` and the thin ``studies/NAME.py`` scripts.

=============  ==================================================================
``reproduce``  the paper's study and its report (:mod:`.reproduce`)
``analysis``   statistics, stability and robustness of every method (:mod:`.analysis`)
``robust``     the robust tuning study (:mod:`.robust`)
``nxn``        the n x n study of plants beyond 2 x 2 (:mod:`.nxn`)
``convergence``  the EAs' convergence over the budget (:mod:`.convergence`)
=============  ==================================================================

Each module parses its own arguments and has ``main(argv=None) -> int`` (the exit status);
the study stage computes and stores (:mod:`toolkit.study`), the report only reads the stores.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

__all__ = ["STUDIES", "ROOT", "main"]

#: The studies by name, in the order ``python -m toolkit study --help`` lists them.
STUDIES = ("reproduce", "analysis", "robust", "nxn", "convergence")

#: The checkout (the package is installed editable): the studies' default results folders are here.
ROOT = Path(__file__).resolve().parents[3]


def main(argv=None) -> int:
    """``python -m toolkit study NAME [args]``: run the study ``NAME`` with ``args``.

    Parameters
    ----------
    argv : list of str, optional
        ``[NAME, *args]`` (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The study's exit status (0; 2 for a bad argument or an unknown study; 130 interrupted).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: python -m toolkit study NAME [args]\n\nNAME is one of: " + ", ".join(STUDIES)
              + "\n(python -m toolkit study NAME --help: the study's own arguments)",
              file=sys.stdout if argv else sys.stderr)
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in STUDIES:
        print(f"python -m toolkit study: error: unknown study {name!r} (choose from {', '.join(STUDIES)})",
              file=sys.stderr)
        return 2
    return importlib.import_module(f"{__name__}.{name}").main(rest)
