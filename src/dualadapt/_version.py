"""The package's version: the installed distribution's, or ``0.0.0+unknown`` in a source tree that
was never installed.  Its own module, so that the modules that print it (the command line, a run's
metrics and report) need not import the package's face."""

from importlib.metadata import PackageNotFoundError, version

__all__ = ["__version__"]

try:
    __version__ = version("dualadapt")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"
