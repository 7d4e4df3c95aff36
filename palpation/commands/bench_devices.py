"""``palpate bench-devices``: round trip and exchange rate of each device protocol over its emulator.

Runs :func:`devices.bench.run_bench` and writes its Markdown report (command, date, machine,
load; JSON beside it) through :func:`depth.report.write_report`, by default into
``assets/docs/reports/bench_devices.md``.
"""

from __future__ import annotations

import argparse

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from depth.report import add_report_option
    from devices.bench import add_arguments as add_bench_arguments

    add_bench_arguments(parser)
    add_report_option(parser, "bench_devices.md")


def run(args: argparse.Namespace) -> int:
    from depth.report import markdown_table, write_report
    from devices.bench import REPORT_HEADERS, format_table, protocols_of, report_rows, run_bench

    protocols = protocols_of(args)
    report = run_bench(args.exchanges, protocols)
    print(format_table(report))
    body = (f"{args.exchanges} exchanges per protocol, each a servo tick's `read()` then `write_force()`, timed "
            "with `perf_counter` after 200 warm-up exchanges.  Serial protocols: the emulator runs in its own "
            "process behind a pseudo-terminal, opened with pyserial as a real port; HID: the in-process emulated "
            "hidapi backend (driver and codec only, no transport).  A real USB link adds its frame time.\n\n"
            + markdown_table(REPORT_HEADERS, report_rows(report), digits=1))
    md, js = write_report(args.report, "Device protocols: round trip and exchange rate over the emulators", body,
                          report, command=f"palpate bench-devices --exchanges {args.exchanges} "
                                          f"--protocols {','.join(protocols)}")
    print(f"wrote {md} and {js}")
    return 0
