#!/usr/bin/env python3
"""The robust study: a nominal and a robust controller per plant, validated on held-out models.

The study is :mod:`toolkit.cli.studies.robust` (its notes, options and examples); this script and
``python -m toolkit study robust [args]`` run the same code. Needs the package importable (the
editable install, or ``PYTHONPATH`` at the checkout).
"""

import sys

try:
    from toolkit.cli.studies.robust import main
except ModuleNotFoundError as exc:  # not the project's Python: say which one to use
    sys.exit(f"studies/robust.py: {exc}; run `make setup`, then .venv/bin/python studies/robust.py")

if __name__ == "__main__":
    sys.exit(main())
