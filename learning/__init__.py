"""Learning: the extended SOM, its controllers, online and batch training, datasets, metrics
and the thesis' experiments. Depends on ``khepera`` (never the other way round)."""

from khepera import __version__

__all__ = ["__version__"]
