"""`python -m mojito.cli ...` (what `torchrun -m mojito.cli train ...` runs): the `mojito` command."""

import sys

from mojito.cli.main import console_main

sys.exit(console_main())
