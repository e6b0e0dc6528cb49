"""``python -m grc``: the same command line as the ``grc`` script."""

from grc.cli.main import main

if __name__ == "__main__":
    main(prog_name="grc")
