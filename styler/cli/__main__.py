"""`python -m styler.cli`: the same as the `styler` command."""

import sys

from styler.cli.main import main

sys.exit(main())
