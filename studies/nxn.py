#!/usr/bin/env python3
"""The n x n study: the paper's procedure on the larger catalogue plants (or plant files).

The study is :mod:`toolkit.cli.studies.nxn` (its notes, options and examples); this script and
``python -m toolkit study nxn [args]`` run the same code. Needs the package importable (the
editable install, or ``PYTHONPATH`` at the checkout).
"""

import sys

try:
    from toolkit.cli.studies.nxn import main
except ModuleNotFoundError as exc:  # not the project's Python: say which one to use
    sys.exit(f"studies/nxn.py: {exc}; run `make setup`, then .venv/bin/python studies/nxn.py")

if __name__ == "__main__":
    sys.exit(main())
