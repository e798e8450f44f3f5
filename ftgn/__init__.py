"""ftgn: trajectory forecasting on temporal graphs.

The distribution maps the repository's top-level folders into this namespace:
``pipeline/`` → ``ftgn.pipeline``, ``modeling/`` → ``ftgn.modeling``, ``cli/`` → ``ftgn.cli``,
``schemas/`` → ``ftgn.schemas``.
"""

__version__ = "0.1.0"
