"""``python -m clothfling.cli``: the same command (torchrun uses this form)."""

import sys

from clothfling.cli import main

sys.exit(main())
