"""``python -m jaxplace.cli``: the ``jaxplace`` command."""

import sys

from jaxplace.cli import main

sys.exit(main())
