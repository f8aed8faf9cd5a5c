"""`python -m polypod`: the command line."""
import sys

from polypod.cli import main

sys.exit(main())
