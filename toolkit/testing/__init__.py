"""Independent references used by the tests and the benchmark (a NumPy step loop, a plain C
loop): they check the library and are never used by it.
"""
