"""Problem scripts: one module per published result, each defining ``PROBLEM``."""
