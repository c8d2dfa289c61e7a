"""``swarm-comparison``'s command line: run the comparison's missing cells, then write ``COMPARISON.md``.

The rows and conditions are :mod:`train.comparison_sizes`', the report :mod:`train.comparison_tables`'
(the two stay apart so that neither imports the other's caller). From the repository root::

    swarm-comparison                          # python -m train.comparison_cli: resumes, then writes the report
    swarm-comparison --report-only            # COMPARISON.md from the lines alone
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from train.comparison import parse_choices
from train.comparison_sizes import CONDITIONS, DEFAULT_OUT, rows, run_missing
from train.comparison_tables import report


def _choose(parser: argparse.ArgumentParser, flag: str, text: str | None, known: list[str]) -> list[str]:
    """A comma list of ``known`` names (all of them when ``text`` is ``None``), else the parser's error."""
    return known if text is None else parse_choices(parser, flag, text, known)


def main(argv: list[str] | None = None) -> int:
    """Run the cells' missing episodes (unless ``--report-only``), then print and write ``COMPARISON.md``."""
    parser = argparse.ArgumentParser(prog="swarm-comparison", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="folder of the new lines and the report")
    parser.add_argument("--conditions", help=f"comma list of {list(CONDITIONS)} to run (default: all)")
    parser.add_argument("--rows", help="comma list of row controllers' names or labels to run (default: all)")
    parser.add_argument("--workers", type=int, help="processes of each sweep (default: every core)")
    parser.add_argument("--report-only", action="store_true", help="only write the report from the lines there")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    args = parser.parse_args(argv)
    every = rows()
    conditions = _choose(parser, "--conditions", args.conditions, list(CONDITIONS))
    names = sorted({r.label for r in every} | {r.controller.split(":")[0] for r in every})
    wanted = set(_choose(parser, "--rows", args.rows, names))
    if not args.report_only:
        chosen = [r for r in every if r.label in wanted or r.controller.split(":")[0] in wanted]
        try:
            run_missing(chosen, conditions, args.out, args.workers, False if args.quiet else None)
        except ValueError as err:
            print(f"swarm-comparison: error: {err}", file=sys.stderr)
            return 2
    text = report(every, args.out)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "COMPARISON.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
