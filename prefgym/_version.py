"""The installed prefgym version (its own module, so anything can read it without importing
the package's public names)."""

__version__ = "0.1.0"
