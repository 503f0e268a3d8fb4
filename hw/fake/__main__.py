"""`python -m hw.fake`: run the fake bus (same as `styler fake-bus`)."""

import sys

from hw.fake.server import main

sys.exit(main())
