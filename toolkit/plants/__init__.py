"""Stage 1, plants: the transfer-function model, the catalogue (the paper's four plants and larger
benchmarks), TOML plant files, pairing analysis and the paper's published numbers.

Imports nothing else from toolkit.
"""
