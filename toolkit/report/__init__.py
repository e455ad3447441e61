"""Stage 6, the report: reads study stores, summarizes them and renders LaTeX tables, macros and
figures. The prose is LaTeX (``report/report.tex``), quoting the generated macros.

Modules: :mod:`~toolkit.report.latex` (number and LaTeX formatting, the one macro writer),
:mod:`~toolkit.report.figures` (figure style and helpers, atomic writes),
:mod:`~toolkit.report.records` (the inf codec, run statistics shared by the sections), and one
module per section: :mod:`~toolkit.report.paper` (with its data,
:mod:`~toolkit.report.paper_summary`, and its macros, :mod:`~toolkit.report.paper_numbers`),
:mod:`~toolkit.report.analysis`, :mod:`~toolkit.report.nxn`. A section imports the shared
modules, never another section's helpers (the n x n section still borrows the paper section's
compute helpers for its checks, until the studies store those results).

Imports only upstream stages.
"""
