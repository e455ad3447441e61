#!/usr/bin/env python3
"""The n x n study: the paper's procedure on the larger catalogue plants (or plant files).

The study is :mod:`toolkit.cli.studies.nxn` (its notes, options and examples); this script and
``python -m toolkit study nxn [args]`` run the same code. Needs the package importable (the
editable install, or ``PYTHONPATH`` at the checkout).
"""

import sys

from toolkit.cli.studies.nxn import main

if __name__ == "__main__":
    sys.exit(main())
