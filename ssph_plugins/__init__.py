"""Built-in PDE plugins of ssph, registered through the same pluggy hooks as third-party ones."""
