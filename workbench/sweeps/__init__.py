"""sweeps subpackage."""
