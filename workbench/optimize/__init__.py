"""optimize subpackage."""
