"""Stage 6, the report: reads study stores, summarizes them and renders LaTeX tables, macros and
figures.

Imports only upstream stages.
"""
