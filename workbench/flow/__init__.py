"""flow subpackage."""
