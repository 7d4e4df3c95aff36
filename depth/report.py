"""Measured reports that write themselves: a Markdown table file and its JSON, side by side.

Every table of measured numbers under ``assets/docs/reports/`` is written by the benchmark that
measured it, through :func:`write_report`; nothing there is typed by hand.  Each report starts
with the command that wrote it, the date, the machine and its load, so a number can be traced
back to where it was measured.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from depth.fileio import atomic_save_bytes, json_default

__all__ = ["REPORTS_DIR", "add_report_option", "command_line", "load_note", "machine_facts", "markdown_table", "target_table",
           "report_header", "write_report"]

#: Where the committed reports live, relative to the repository root (the benchmarks' default).
REPORTS_DIR = Path("assets") / "docs" / "reports"


def machine_facts(at_start: bool = False) -> dict[str, Any]:
    """Date, platform, CPU count and model, load average, Python and numpy versions of this run.

    ``at_start``: the caller samples these before its measurements (the header then says the load
    was taken at the start); by default they are taken when the report is written.
    """
    facts: dict[str, Any] = {"date": time.strftime("%Y-%m-%d %H:%M %Z"), "machine": platform.platform(),
                             "cpus": os.cpu_count(), "python": platform.python_version(),
                             "load_sampled": "at the start" if at_start else "when the report was written"}
    try:
        facts["load_average"] = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        facts["load_average"] = None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                facts["cpu_model"] = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import numpy

    facts["numpy"] = numpy.__version__
    return facts


def load_note(facts: Mapping[str, Any]) -> str:
    """A sentence saying the machine was under load (1-minute load average above 1), else ``""``."""
    load = facts.get("load_average")
    if not load or load[0] <= 1.0:
        return ""
    return (f"  The machine was under load ({load[0]:.2f} runnable processes on average over the last minute, "
            f"{facts.get('cpus')} CPUs): wall times and their tails are the other processes' as much as this code's.")


def report_header(title: str, command: str, facts: Mapping[str, Any]) -> str:
    """The first lines of a report: title, the command that wrote it, when and where (and the load)."""
    cpu = facts.get("cpu_model", "unknown CPU")
    return (f"# {title}\n\n"
            f"Written by `{command}` on {facts.get('date')}: {facts.get('machine')}, {facts.get('cpus')} CPUs "
            f"({cpu}), load average {facts.get('load_average')} {facts.get('load_sampled', 'at the start')}; Python {facts.get('python')}, "
            f"numpy {facts.get('numpy')}.{load_note(facts)}  Do not edit by hand: run the command again.\n")


def _running_program() -> str:
    """How this process was started: ``python -m package.module`` when run with -m, else the script."""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    if spec is not None and spec.name:
        return f"python -m {spec.name.removesuffix('.__main__')}"
    return Path(sys.argv[0]).name or "python"


def command_line(prog: str, argv: Sequence[str] | None) -> str:
    """``prog`` and its arguments as one would type them (the ``command`` of a report)."""
    import shlex

    return " ".join([prog, *(shlex.quote(str(a)) for a in (sys.argv[1:] if argv is None else argv))])


def _cell(value: Any, digits: int) -> str:
    if isinstance(value, bool) or value is None:
        return "—" if value is None else str(value)
    if isinstance(value, float):
        if value != value:  # NaN
            return "—"
        return f"{value:.{digits}f}" if abs(value) >= 10 ** -digits or value == 0 else f"{value:.2e}"
    return str(value)


def markdown_table(headers: Sequence[str], rows: Iterable[Sequence[Any]], digits: int = 3) -> str:
    """A GitHub Markdown table; floats with ``digits`` decimals, ``None``/NaN as a dash."""
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    for row in rows:
        if len(row) != len(headers):
            raise ValueError(f"markdown_table: a row has {len(row)} cells for {len(headers)} headers")
        lines.append("| " + " | ".join(_cell(v, digits) for v in row) + " |")
    return "\n".join(lines) + "\n"


def target_table(rows: Iterable[Sequence[Any]]) -> str:
    """A table of targets against what this run measured: rows of (target, measured, met).

    ``met`` is True / False, or None where the run cannot tell (e.g. a target for an idle
    machine measured on a loaded one); the table is written by the benchmark that measured the
    numbers, so the docs link to it instead of restating them."""
    verdict = {True: "met", False: "not met", None: "see note"}
    return markdown_table(["target", "measured in this run", "verdict"],
                          [[target, measured, verdict[met]] for target, measured, met in rows])


def write_report(path_md: str | os.PathLike, title: str, body: str, data: Mapping[str, Any],
                 command: str | None = None, facts: Mapping[str, Any] | None = None) -> tuple[Path, Path]:
    """Write ``path_md`` (header + ``body``) and the JSON beside it (same stem), both atomically.

    ``data`` is what was measured (JSON-serialisable); the command and the machine facts are stored
    with it under ``"command"`` and ``"machine"`` (they replace keys of those names in ``data``).
    Returns the two paths.
    """
    facts = dict(facts or machine_facts())
    command = command or command_line(_running_program(), None)
    path_md = Path(path_md)
    path_json = path_md.with_suffix(".json")
    markdown = report_header(title, command, facts) + "\n" + body.rstrip() + "\n"
    atomic_save_bytes(path_md, markdown.encode("utf-8"))
    payload = {**dict(data), "command": command, "machine": facts}
    atomic_save_bytes(path_json, (json.dumps(payload, indent=1, default=json_default) + "\n").encode("utf-8"))
    return path_md, path_json


def add_report_option(parser: Any, default_name: str, *aliases: str) -> None:
    """A benchmark's ``--report FILE.md`` option (``aliases`` too): default ``REPORTS_DIR / default_name``."""
    parser.add_argument("--report", *aliases, dest="report", default=str(REPORTS_DIR / default_name),
                        metavar="FILE.md", help="Markdown report, JSON beside it (default %(default)s)")


def publish_report(path_md: str | os.PathLike, title: str, body: str, data: Mapping[str, Any],
                   command: str | None = None) -> tuple[Path, Path]:
    """What a benchmark's ``main`` does last: print ``body``, :func:`write_report` it, say where it went."""
    print(body)
    md, js = write_report(path_md, title, body, data, command=command)
    print(f"saved {md} and {js}")
    return md, js
