"""``python -m iwip_fmu.orchestration.cli``: the ``iwip-fmu`` command."""

import sys

from . import main

sys.exit(main())
