"""The package version, in a module of its own so that every layer can read it without
importing the package facade ``femld/__init__``."""

__version__ = "0.1.0"
