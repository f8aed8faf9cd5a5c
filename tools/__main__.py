"""`python -m polypod`: the command line."""
import sys

try:
    from polypod.cli import main
except KeyboardInterrupt:
    sys.stderr.write("\npolypod: interrupted\n")
    sys.exit(130)

sys.exit(main())
