"""``python -m needle_gym``: the same as the ``needle-gym`` command."""

import sys

from needle_gym.cli import main

sys.exit(main())
