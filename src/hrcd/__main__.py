"""``python -m hrcd``: the command line."""

from hrcd.cli import main

main()
