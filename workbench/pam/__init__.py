"""pam subpackage."""
