"""``python -m taylor_npc``: the ``taylor-npc`` command."""
import sys

from taylor_npc.cli import main

sys.exit(main())
