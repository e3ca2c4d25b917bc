"""``python -m dualadapt``: the command line."""

from .cli import main

main(prog_name="dualadapt")
