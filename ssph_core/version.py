"""The package version (one place; ``ssph_core.__version__`` and run metadata read it)."""
__version__ = "0.1.0"
