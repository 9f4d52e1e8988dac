"""``python -m peltier_chamber.nodes NODE [--ros-args ...]``: run one node executable."""
import sys


def main() -> int:
    from .bringup import NODE_MAINS
    if len(sys.argv) < 2 or sys.argv[1] not in NODE_MAINS:
        print(f'usage: python -m peltier_chamber.nodes {{{",".join(NODE_MAINS)}}} [--ros-args ...]',
              file=sys.stderr)
        return 2
    name = sys.argv.pop(1)
    return NODE_MAINS[name]()


if __name__ == '__main__':
    try:
        sys.exit(main())
    except KeyboardInterrupt:
        # Ctrl-C (or chamber_bringup stopping its processes) while the node was still being
        # imported or built, before it spins: stop quietly, as Ctrl-C does later
        sys.exit(130)
