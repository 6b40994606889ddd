"""Thin entry points; the work lives in the package."""
