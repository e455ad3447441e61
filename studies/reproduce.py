#!/usr/bin/env python3
"""Reproduce the paper's study: every plant x algorithm x run, then the report's tables and figures.

The study is :mod:`toolkit.cli.studies.reproduce` (its notes, options and examples); this script and
``python -m toolkit study reproduce [args]`` run the same code. Needs the package importable (the
editable install, or ``PYTHONPATH`` at the checkout).
"""

import sys

try:
    from toolkit.cli.studies.reproduce import main
except ModuleNotFoundError as exc:  # not the project's Python: say which one to use
    sys.exit(f"studies/reproduce.py: {exc}; run `make setup`, then .venv/bin/python studies/reproduce.py")

if __name__ == "__main__":
    sys.exit(main())
