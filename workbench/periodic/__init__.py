"""periodic subpackage."""
