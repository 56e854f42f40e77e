"""The paper-style result tables (percent, one decimal), in markdown for reports and aligned text for terminals.

Their columns are `mojito.scoring.metrics.paper_columns`: NAVSIM v1.1 (Table 1: NC DAC TTC Comf. EP PDMS) and v2
(NC DAC DDC TLC EP TTC LK HC EC EPDMS), named by the scorer's result keys.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from mojito.scoring.metrics import paper_columns

def pct(x: float | None) -> str:
    """A rate in [0, 1] as a percentage with one decimal; a dash when it is missing."""
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}"


def render(header: Sequence[str], rows: Sequence[Sequence[str]], markdown: bool = True) -> str:
    """A table as markdown (`| a | b |`) or as right-aligned text columns."""
    if markdown:
        lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
        return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in rows])
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows)]
    return "\n".join("  ".join(str(x).rjust(w) for x, w in zip(row, widths)) for row in [header, *rows])


def bold_best(rows: list[list[str]], first: int) -> None:
    """Bold (markdown) the best value of each numeric column from `first` on, in place."""
    for c in range(first, len(rows[0]) if rows else 0):
        values = [float(row[c]) for row in rows if row[c] != "–"]
        best = max(values) if values else None
        for row in rows:
            if row[c] != "–" and float(row[c]) == best:
                row[c] = f"**{row[c]}**"


def agent_table(results: Sequence[Any], version: str = "v1", markdown: bool = True) -> str:
    """The paper-style table of several `mojito.eval.EvalResult`s for one NAVSIM version. Without any EC
    (no scene with its previous frame) the v2 table ends in the EPDMS form without EC."""
    with_ec = version == "v1" or not all(math.isnan(r.mean("v2_epdms")) for r in results)
    columns = paper_columns(version, with_ec=with_ec)
    header = ["Agent", *(c for c, _ in columns)]
    rows = [[r.agent, *(pct(r.mean(f"{version}_{k}")) for _, k in columns)] for r in results]
    return render(header, rows, markdown)
