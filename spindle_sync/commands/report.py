"""Turn the telemetry log of a live run into the report of a dry run.

Reads the log that `piezoturn run` wrote (its events file LOG and the binary telemetry file
beside it: the daemon's tool positions, set-points, commands and spindle phase at every tick,
the CNC's axes, sync points and alarms; a log cut short by a crash reads up to its last whole
record and is reported as not completed), cuts the part from
them with the same surface model as `piezoturn simulate`, and prints the same summary; with
--report DIR it writes metrics.json, the PNG plots and report.html (atomically), with --json it
prints the metrics document (the schema of `piezoturn simulate --json`, plus a "live" section:
how the run ended and what telemetry the link lost). The program and the config names, the stock
and the tolerances are taken from the log's header (--tolerance judges against others). Exit
status: 0 for a run that completed with the part within tolerance, 1 for a run that did not
(or a failed verdict: E_OUT_OF_TOLERANCE, ... on stderr), 2 when the log cannot be read or is
not the log of `piezoturn run`.

Example:

  piezoturn run examples/elliptical-disk.ngc --log build/ellipse.run.jsonl
  piezoturn report build/ellipse.run.jsonl --report build/ellipse-live
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from spindle_sync.commands._common import (add_part_options, checked_input_file, checked_output,
                                           print_verdict)

__all__ = ["add_arguments", "run", "print_documents", "timing_words"]


def add_arguments(parser) -> None:
    """Register the command's arguments."""
    parser.add_argument("log", help="the log of `piezoturn run` (its events file, NAME.jsonl; "
                                    "the telemetry NAME.tlm beside it)")
    parser.add_argument("--report", metavar="DIR", default=None,
                        help="write metrics.json, plots and report.html into DIR")
    parser.add_argument("--json", action="store_true", help="print the metrics document")
    add_part_options(parser, stock=False)


def print_documents(args, result, doc: dict, extra: dict) -> int:
    """Write the report and print the summary or the document (shared with `piezoturn run`);
    returns the exit status."""
    from spindle_sync.report import summary_text, write_report
    if getattr(args, "report", None):
        write_report(args.report, result, doc, extra)
    live = doc.get("live", {})
    if args.json:
        print(json.dumps(doc, indent=1))
    else:
        # how the run ended; whether the part is good is the verdict's, below
        state = "completed" if live.get("finished") and not live.get("fault") else "did not complete"
        print(f"live run {state}: {live.get('telemetry_records', 0)} telemetry records, "
              f"{live.get('telemetry_lost', 0)} lost on the line (interpolated)")
        timing = timing_words(live.get("timing") or {})
        if timing:
            print(timing)
        print(summary_text(doc))
        if args.report:
            print(f"report: {Path(args.report) / 'report.html'}")
    for words in [live.get("fault"), live.get("alarm"), *live.get("problems", [])]:
        if words:
            print(f"run: {words}", file=sys.stderr)
    print_verdict(doc)
    return 0 if doc["ok"] else 1


def timing_words(t: dict) -> str:
    """One line on how the daemon kept time during the run ('' when the log has none).

    Examples
    --------
    >>> timing_words({"clock": "simulated", "mode": "degraded", "stalls": 2,
    ...               "caught_up_ticks": 140, "max_latency_us": 14500.0})
    'daemon: simulated clock (degraded mode): 2 stall(s), the longest 14.5 ms, 140 tick(s) caught up'
    """
    if not t.get("clock"):
        return ""
    head = f"daemon: {t['clock']} clock ({t.get('mode', '?')} mode)"
    stalls = int(t.get("stalls") or 0)
    if not stalls:
        return head + ": no stall"
    longest = float(t.get("max_us") or t.get("max_latency_us") or 0.0) / 1e3
    words = f"{head}: {stalls} stall(s), the longest {longest:.1f} ms"
    if t["clock"] == "simulated":
        return words + f", {int(t.get('caught_up_ticks') or 0)} tick(s) caught up"
    return words + f", {int(t.get('missed_ticks') or 0)} tick(s) missed"


def run(args) -> int:
    """Build the report of a live run's log; 0 when the run had completed."""
    checked_input_file(args.log, "the log")
    checked_output(args.report, directory=True)
    from spindle_sync.livejob import LiveError, report_from_log
    tolerances: dict = {}
    for item in args.tolerance or ():
        tolerances.update(item)
    try:
        result, doc, extra = report_from_log(args.log, tolerances=tolerances or None)
    except LiveError as exc:           # the log is unreadable or not a run's: an input error
        print(f"piezoturn report: error: {exc}", file=sys.stderr)
        return 2
    except UnicodeDecodeError:
        print(f"piezoturn report: error: {args.log}: not UTF-8 text: not the log of "
              "`piezoturn run`", file=sys.stderr)
        return 2
    return print_documents(args, result, doc, extra)
