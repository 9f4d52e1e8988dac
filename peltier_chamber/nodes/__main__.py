"""``python -m peltier_chamber.nodes NODE [--ros-args ...]``: run one node executable."""
import sys

from .bringup import NODE_MAINS


def main() -> int:
    if len(sys.argv) < 2 or sys.argv[1] not in NODE_MAINS:
        print(f'usage: python -m peltier_chamber.nodes {{{",".join(NODE_MAINS)}}} [--ros-args ...]',
              file=sys.stderr)
        return 2
    name = sys.argv.pop(1)
    return NODE_MAINS[name]()


if __name__ == '__main__':
    sys.exit(main())
