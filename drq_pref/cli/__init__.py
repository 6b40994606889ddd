"""Thin entry points (drq-pref-train, -eval, -label, -report, -wallclock); the work lives in the package.

The top of the house: may import every part; no part imports it.
"""
