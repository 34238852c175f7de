"""What the CLI prints beyond one-liners: rich tables for the console (imported by the commands
that print them, so ``sideslip --help`` does not load rich's tables)."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sideslip.io.log_info import LogInfo


def compact_fields(fields: list[str]) -> str:
    """``a.x, a.y, w[0], w[1]`` as ``a.{x,y}, w[0..1]`` (field paths of a message)."""
    groups: dict[tuple[str, str], list[str]] = {}
    for f in fields:
        if f.endswith("]"):
            key, leaf = (f[:f.rindex("[")], "[]"), f[f.rindex("[") + 1:-1]
        else:
            head, _, leaf = f.rpartition(".")
            key = (head, ".")
        groups.setdefault(key, []).append(leaf)
    parts = []
    for (head, kind), leaves in groups.items():
        if kind == "[]":
            parts.append(f"{head}[{leaves[0]}..{leaves[-1]}]" if len(leaves) > 1
                         else f"{head}[{leaves[0]}]")
        elif not head:
            parts += leaves
        else:
            parts.append(f"{head}.{leaves[0]}" if len(leaves) == 1
                         else f"{head}.{{{','.join(leaves)}}}")
    return ", ".join(parts)


def print_info(found: LogInfo, console: Any = None) -> None:
    """``sideslip info``: a table of the log's columns, topics or channels (headers as Text,
    so ``rate [Hz]`` is not read as markup), ROS fields below it, notes on stderr."""
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text

    console = console or Console()
    length = "" if found.duration is None else f", {found.duration:.1f} s"
    what = {"table": "columns", "ros": "topics", "mdf": "channels"}[found.kind]
    title = f"{found.path.name}: {found.format}, {len(found.entries)} {what}{length}"
    table = Table(title=title, min_width=min(len(title) + 4, console.width))
    heads = {"table": ("column", "dtype", "rows", "finite", "min", "max", "rate [Hz]"),
             "ros": ("topic", "type", "messages", "rate [Hz]"),
             "mdf": ("channel", "group", "unit", "samples", "rate [Hz]", "group comment")}
    for head in heads[found.kind]:
        table.add_column(Text(head), justify="right" if head in (
            "rows", "finite", "min", "max", "rate [Hz]", "messages", "samples", "group")
            else "left", overflow="fold")

    def num(x: float | None, spec: str = ".4g") -> str:
        return "-" if x is None else format(x, spec)

    for e in found.entries:
        rate = num(e.rate, ".1f")
        cells: tuple[str, ...]
        if found.kind == "table":
            cells = (e.name, e.type, str(e.count), num(e.finite, "d"), num(e.minimum),
                     num(e.maximum), rate)
        elif found.kind == "ros":
            cells = (e.name, e.type, str(e.count), rate)
        else:
            cells = (e.name, str(e.group), e.unit or "", str(e.count), rate, e.comment)
        table.add_row(*(Text(c) for c in cells))
    console.print(table)
    if found.kind == "ros":  # below the table: fields lists are long, topics narrow
        console.print(Text("numeric fields (for [channels.<name>] source = "
                           "\"<topic>.<field>\"):"))
        for e in found.entries:
            console.print(Text(f"  {e.name}: {compact_fields([f for f, _ in e.fields]) or '-'}"))
    for note in found.notes:
        print(f"note: {note}", file=sys.stderr)
