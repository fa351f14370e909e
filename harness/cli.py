"""The `denoisebench` command. Each subcommand lives in harness/cmd_<name>.py."""
from __future__ import annotations

import argparse
import importlib
import os
import sys

from denoisebench.core.errors import InputError

from .provenance import version_text

# Order here is the order in --help.
COMMANDS = ("scenes", "render", "export_bmfr", "import_bmfr", "denoisers", "bench", "run", "sweep", "report", "compare",
            "leaderboard")


class _Version(argparse.Action):
    """--version, worked out only when asked (it runs git)."""

    def __call__(self, parser, namespace, values, option_string=None):
        print(version_text())
        parser.exit(0)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="denoisebench",
        description="Render path-traced sequences, run real-time denoisers on them, and report metrics.",
    )
    parser.add_argument("--version", action=_Version, nargs=0, help="print the version (and commit) and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"denoisebench.harness.cmd_{name}")
        except ModuleNotFoundError as e:
            if e.name == f"denoisebench.harness.cmd_{name}":
                continue
            raise
        mod.register(sub)
    return parser



def _undecodable(parser: argparse.ArgumentParser, args) -> str | None:
    """The first argument that is not valid UTF-8 (a file name from another encoding), described."""
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[args.command]
    names = {a.dest: (a.option_strings[-1] if a.option_strings else a.dest) for a in sub._actions}
    for dest, value in vars(args).items():
        for v in value if isinstance(value, list) else [value]:
            if isinstance(v, (str, os.PathLike)):
                text = os.fspath(v)
                try:
                    text.encode("utf-8")
                except UnicodeEncodeError:
                    raw = os.fsencode(text)
                    return (f"{names.get(dest, dest)} {raw!r}: the name is not valid UTF-8; results record file names "
                            "in JSON and HTML, so rename the file or folder")
    return None


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    bad = _undecodable(parser, args)
    if bad:
        print(f"denoisebench: error: {bad}", file=sys.stderr)
        return 2
    try:
        rc = args.func(args)
    except InputError as e:
        print(f"denoisebench: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("denoisebench: interrupted; completed frames are kept and the next run resumes", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
