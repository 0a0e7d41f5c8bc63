__version__ = "0.3.0.dev0"  #: the one place the version is written (pyproject reads it)
