"""``python -m dualadapt``: the command line."""

from .cli import main

if __name__ == "__main__":  # (not again in a worker process that imports the main module)
    main(prog_name="dualadapt")
