"""kbt plot: the paper's Fig 3 from evolution run directories."""

from __future__ import annotations

import click


@click.command()
@click.argument("run_dirs", metavar="RUN_DIR...", nargs=-1, required=True, type=click.Path(file_okay=False))
@click.option("-o", "--output", required=True, metavar="FILE.png|.svg|.pdf",
              help="The picture; its format comes from the name.")
@click.option("--every", type=click.IntRange(min=1), default=5, show_default=True,
              help="A box plot of the lineages' maxima every this many generations.")
@click.option("--title", default=None, help="Title of the evolution panel.")
def plot(run_dirs: tuple[str, ...], output: str, every: int, title: str | None) -> None:
    """Draw Fig 3: max fitness per generation across lineages, and the final re-evaluation."""
    from kbt.plot import write_fig3

    write_fig3(list(run_dirs), output, every, title)
    click.echo(f"wrote {output}", err=True)
