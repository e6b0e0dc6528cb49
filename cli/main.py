"""grc command line (being written)."""

import click


@click.group()
def main() -> None:
    """grc: execute cost-space paths in deformable environments."""
