"""``python -m studies.bench``: same as ``python -m studies.bench.bench``."""

from .bench import cli

cli()
