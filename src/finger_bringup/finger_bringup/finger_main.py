"""`finger`'s entry point, kept light: a Ctrl-C while the command still imports (over a second:
numpy, the launcher, the controller registry) ends it in one line with code 130, not a traceback."""
import sys


def main() -> int:
    try:
        from .cli import main as cli_main
    except KeyboardInterrupt:
        print("finger: interrupted", file=sys.stderr)
        return 130
    return cli_main()
