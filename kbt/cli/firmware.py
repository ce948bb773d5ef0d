"""kbt firmware: a complete kilobot program (controller, tree, runtime, Makefile) from a tree."""

from __future__ import annotations

import click

from kbt.compile import OverBudgetError
from kbt.errors import KbtError
from kbt.io import read_tree

from .common import json_option, print_json, tree_file
from .size import budget_options, make_budget


class LimitError(KbtError):
    """The built program does not fit the robot (a failed check: exit 1)."""

    exit_code = 1


@click.command()
@tree_file
@click.option("-o", "--output", metavar="DIR", required=True, help="Write the program into DIR (atomically).")
@click.option("--force", is_flag=True, help="Overwrite the program in a non-empty DIR.")
@click.option("--allow-over-budget", is_flag=True, help="Build a tree over the kilobot's budget anyway.")
@click.option("--classifier", type=click.Choice(["dlp", "ambient"]), default="dlp", show_default=True,
              help="Region sensing: the paper's DLP colour-wheel patterns, or a plain ambient-light threshold.")
@click.option("--dlp-nest", type=click.Choice(["black", "primary", "secondary", "magenta"]), default="magenta",
              show_default=True, help="DLP: the colour class projected on the nest.")
@click.option("--dlp-food", type=click.Choice(["black", "primary", "secondary", "magenta"]), default="primary",
              show_default=True, help="DLP: the colour class projected on the food.")
@click.option("--ambient-nest-below", type=click.IntRange(0, 1023), default=300, show_default=True,
              help="Ambient: readings below this are the nest.")
@click.option("--ambient-food-above", type=click.IntRange(0, 1023), default=700, show_default=True,
              help="Ambient: readings above this are the food.")
@click.option("--no-size", is_flag=True, help="Do not build for the AVR to measure flash and RAM.")
@json_option
@budget_options
def firmware(file: str, output: str, force: bool, allow_over_budget: bool, classifier: str, dlp_nest: str,
             dlp_food: str, ambient_nest_below: int, ambient_food_above: int, no_size: bool, as_json: bool,
             tree_budget: int, stack_budget: int, stack_per_level: int) -> None:
    """Write a kilobot program for a tree: the paper's controller in C around it, and a Makefile.

    DIR gets controller.c (messages, gradients, density, region sensing,
    food, motors), kbt_config.h, bt_tree.h (kbt compile), bt.h and bt.c
    (kbt's runtime), kbt_kilolib/ (kbt's declarations of the kilolib API)
    and a Makefile: `make KILOLIB=/path/to/kilolib` builds controller.hex for
    KiloGUI; `make check` sizes it without kilolib. With avr-gcc installed
    the program is also built here and its flash and RAM reported (exit 1 if
    it does not fit: 28 KiB flash, 2 KB RAM with the tree pool and stack
    budgets).
    """
    from kbt.firmware import FLASH_LIMIT, RAM_BYTES, Config, program_files, write_program
    from kbt.firmware.build import ToolMissing, avr_size
    from kbt.resources import resources

    tree = read_tree(file)
    source = "<stdin>" if file == "-" else file
    budget = make_budget(tree_budget, stack_budget, stack_per_level)
    config = Config(classifier=classifier, dlp_nest=dlp_nest, dlp_food=dlp_food,
                    ambient_nest_below=ambient_nest_below, ambient_food_above=ambient_food_above)
    try:
        files = program_files(tree, source, config, budget, force=allow_over_budget)
    except OverBudgetError as err:
        raise OverBudgetError(str(err).replace("not compiled", "no program written")
                              .replace("pass --force", "pass --allow-over-budget")) from None
    paths = write_program(files, output, force=force)
    res = resources(tree, budget)
    size, size_error = None, None
    if not no_size:
        try:
            size = avr_size(files, res.tr_size, budget.tree_bytes, budget.stack_bytes)
        except ToolMissing as err:
            size_error = f"{err}; sizes not measured"
    report = {"tree": source, "output": output, "files": sorted(files), "config": config.as_dict(),
              "resources": res.as_dict(), "avr": size.as_dict() if size else None, "avr_error": size_error}
    if as_json:
        print_json(report)
    else:
        click.echo(f"wrote {output}: {len(paths)} files (make KILOLIB=/path/to/kilolib builds controller.hex)",
                   err=True)
        if size_error:
            click.echo(size_error, err=True)
        elif size is not None:
            click.echo(f"AVR ({size.compiler}, kilolib's flags, without kilolib's own code): flash {size.flash} "
                       f"of {FLASH_LIMIT} bytes; RAM {size.ram} bytes (tree image {res.tr_size}), with the tree "
                       f"pool and stack at their budgets {size.ram_program} + {budget.tree_bytes} + "
                       f"{budget.stack_bytes} = {size.ram_budgeted} of {RAM_BYTES}", err=True)
    if size is not None and not size.ok:
        raise LimitError(f"{source}: the program does not fit the kilobot: flash {size.flash} of {FLASH_LIMIT}, "
                         f"RAM {size.ram_budgeted} of {RAM_BYTES} with the budgets")
