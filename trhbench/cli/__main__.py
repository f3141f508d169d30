"""`python -m trhbench.cli ...` is `bench ...`."""
import sys

from trhbench.cli import main

sys.exit(main())
