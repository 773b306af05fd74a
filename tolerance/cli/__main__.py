"""`python -m tolerance.cli`."""
from . import main

main()
