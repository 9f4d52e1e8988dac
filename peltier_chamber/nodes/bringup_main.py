"""``python -m peltier_chamber.nodes.bringup_main``: the ``chamber_bringup`` script."""
import sys

from .bringup import main

if __name__ == '__main__':
    sys.exit(main())
