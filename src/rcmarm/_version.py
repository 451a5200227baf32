"""The version of rcmarm (a module of its own: the layers below the top-level package read it
without importing :mod:`rcmarm`'s facade)."""

__version__ = "0.1.0"
