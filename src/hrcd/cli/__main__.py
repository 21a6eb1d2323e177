"""``python -m hrcd.cli``."""

from hrcd.cli import main

main()
