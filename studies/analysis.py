#!/usr/bin/env python3
"""Analysis beyond the paper: 30-run statistics of five optimizers, then stability and robustness.

The study is :mod:`toolkit.cli.studies.analysis` (its notes, options and examples); this script and
``python -m toolkit study analysis [args]`` run the same code. Needs the package importable (the
editable install, or ``PYTHONPATH`` at the checkout).
"""

import sys

try:
    from toolkit.cli.studies.analysis import main
except ModuleNotFoundError as exc:  # not the project's Python: say which one to use
    sys.exit(f"studies/analysis.py: {exc}; run `make setup`, then .venv/bin/python studies/analysis.py")

if __name__ == "__main__":
    sys.exit(main())
