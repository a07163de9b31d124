"""`snn-deploy report RUN_DIR --out DIR`: the energy/latency comparison report of a run."""

from __future__ import annotations

import argparse

from toolchain.commands.options import HelpFormatter, add_force


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "report", help="write the comparison report (Markdown, HTML, PNG) of a run directory",
        formatter_class=HelpFormatter,
        description="Gather what the other commands wrote into RUN_DIR (train/*/metrics.json, export/*/export.json, "
                    "simulate/*.json, baseline/*.json, data/stats.json, manifest.json) and write report.md, "
                    "report.html, tables.json and PNG figures into --out. Nothing is retrained; the same run "
                    "directory always gives the same report.")
    parser.add_argument("run_dir", help="run directory (as written by `snn-deploy demo`)")
    parser.add_argument("--out", metavar="DIR", help="output directory (default: RUN_DIR/report)")
    add_force(parser, "an existing DIR")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from toolchain.report.render import write_report

    out = Path(args.out) if args.out else Path(args.run_dir) / "report"
    path = write_report(args.run_dir, out, force=args.force)
    print(f"report: {path} (HTML: {path.with_name('report.html')})")
    return 0
