#!/usr/bin/env python3
"""Convergence of the GA, ES and CA on the paper's plants: best J against evaluations.

The study is :mod:`toolkit.cli.studies.convergence` (its notes, options and examples); this script and
``python -m toolkit study convergence [args]`` run the same code. Needs the package importable (the
editable install, or ``PYTHONPATH`` at the checkout).
"""

import sys

try:
    from toolkit.cli.studies.convergence import main
except ModuleNotFoundError as exc:  # not the project's Python: say which one to use
    sys.exit(f"studies/convergence.py: {exc}; run `make setup`, then .venv/bin/python studies/convergence.py")

if __name__ == "__main__":
    sys.exit(main())
