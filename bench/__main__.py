"""``python -m bench``: the benchmark command without the project CLI."""

import typer

from .cli import bench

typer.run(bench)
