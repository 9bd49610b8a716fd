"""``python -m taylor_npc.cli``: the ``taylor-npc`` command."""
import sys

from . import main

sys.exit(main())
