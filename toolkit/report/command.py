"""The command line of a report section: ``python -m toolkit.report.<section> RESULTS_DIR REPORT_DIR``."""

from __future__ import annotations

from pathlib import Path

__all__ = ["section_main"]


def section_main(argv, prog: str, doc: str, generate_fn, subdir: str = "", **kw) -> int:
    """``prog RESULTS_DIR REPORT_DIR [--no-figures]``: ``generate_fn`` and a line saying what it wrote
    (into ``REPORT_DIR/subdir``); a missing study ends with exit status 2."""
    import argparse
    ap = argparse.ArgumentParser(prog=prog, description=doc.splitlines()[0])
    ap.add_argument("results_dir")
    ap.add_argument("report_dir")
    ap.add_argument("--no-figures", action="store_true")
    args = ap.parse_args(argv)
    try:
        s = generate_fn(args.results_dir, args.report_dir, figures=not args.no_figures, **kw)
    except FileNotFoundError as e:
        ap.exit(2, f"error: {e}\n")
    print(f"wrote {len(s['files'])} files to {Path(args.report_dir) / subdir if subdir else args.report_dir}")
    return 0
