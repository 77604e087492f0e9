"""``python -m fgslam`` is the ``fgslam`` command."""

import sys

from fgslam.cli.main import main

sys.exit(main())
