"""Shared output for benchmarks: a readable table, or one JSON object with the same figures."""

from __future__ import annotations

import json
import platform
import sys


def emit(title: str, rows: list[dict], as_json: bool, notes: list[str] | None = None) -> None:
    if as_json:
        print(json.dumps({"benchmark": title, "python": platform.python_version(),
                          "machine": platform.machine(), "results": rows}))
        return
    from rich.console import Console
    from rich.table import Table

    t = Table(title=title)
    cols = list(rows[0]) if rows else []
    for c in cols:
        t.add_column(c, justify="right" if isinstance(rows[0][c], (int, float)) else "left")
    for r in rows:
        t.add_row(*[f"{v:,.1f}" if isinstance(v, float) else f"{v:,}" if isinstance(v, int) else str(v)
                    for v in (r[c] for c in cols)])
    con = Console(file=sys.stdout, width=160)
    con.print(t)
    for n in notes or []:
        con.print(n)
