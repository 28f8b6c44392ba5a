"""observability subpackage."""
