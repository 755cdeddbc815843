"""rigconsole: a browser operator console for a remotely operated inspection arm."""

__version__ = "0.1.0"
