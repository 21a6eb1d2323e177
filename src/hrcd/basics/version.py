"""hrcd's version (its own module, so that reports can name it without the package facade)."""

__version__ = "0.1.0"
