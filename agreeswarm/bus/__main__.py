"""``python -m agreeswarm.bus``: the tables of keys and payloads of docs/protocol.md."""
import argparse
import re
import sys

from .schema import markdown


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m agreeswarm.bus",
        description="Print the tables of message kinds, keys and payload fields, as "
                    "docs/protocol.md shows them (from agreeswarm/bus/kinds.py).")
    p.add_argument("--write", metavar="FILE",
                   help="put them in place of FILE's <!-- kinds: begin ... --> block")
    args = p.parse_args(argv)
    if args.write is None:
        sys.stdout.write(markdown())
        return 0
    with open(args.write) as f:
        text = f.read()
    new, n = re.subn(r"(<!-- kinds: begin[^\n]*-->\n).*?(<!-- kinds: end -->)",
                     lambda m: m.group(1) + markdown() + m.group(2), text, flags=re.S)
    if n != 1:
        p.error(f"{args.write} has no <!-- kinds: begin --> ... <!-- kinds: end --> block")
    with open(args.write, "w") as f:
        f.write(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
