"""Stage 4, analysis of tuned controllers: robustness (Luyben's L_cm, loop margins, worst-case
cost), the statistics of repeated runs and the classical tuning rules (Ziegler-Nichols, BLT).

Imports only upstream stages (plants, loop, optimize).
"""
