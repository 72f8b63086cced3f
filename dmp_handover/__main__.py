"""``python -m dmp_handover``: the same as the ``dmp-handover`` command."""

import sys

from dmp_handover.cli import main

sys.exit(main())
