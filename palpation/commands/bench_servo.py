"""``palpate bench-servo``: the servo benchmarks of :mod:`palpation.bench`."""

from palpation.bench import add_arguments, run

__all__ = ["add_arguments", "run"]
