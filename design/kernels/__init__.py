"""The compiled batched simulator (issue 20): the closed loop of :mod:`design.simulate` in numba.

(Docstring completed below.)
"""
