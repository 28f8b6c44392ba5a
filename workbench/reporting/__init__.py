"""Reporting: tables, figures and the reproduction report.

This is the only subpackage that imports matplotlib (always with the
non-interactive Agg backend). Plot functions take a result (and an optional
``ax``), return the figure, never call ``show()`` and never compute.
"""
