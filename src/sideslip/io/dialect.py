"""CSV dialects: which character separates the fields and which one marks the decimals.

A European Excel export writes ``t;steer;yaw_rate`` and ``0,01;0,002;...``: ';' between the
fields because ',' is the decimal mark. :func:`sniff` decides from the header and the first
rows (at most :data:`SNIFF_ROWS` lines in the first :data:`SNIFF_BYTES` bytes), so the plain
file costs a few microseconds and the parser (Arrow, or pandas) is then told exactly what to
read:

Separator
    ',' when the header splits at ',' (the plain file, read as before); else the one of ';' and
    tab that splits it; a header that splits at several is decided by the rows that agree with
    it, and is an error when that does not decide it. A one-column header reads as ','.
Decimal mark
    ',' when the cells of the first rows hold numbers with a decimal comma (``0,01``) and none
    with a decimal point; '.' otherwise. A ','-separated file can have decimal commas only
    inside quotes (``"0,01"``), and only then are its cells looked at.
What is refused
    A row with more fields than the header: ',' as both separator and decimal mark without
    quotes (``0,01,0,002`` under ``t,steer``) cannot be told apart, and pandas would read the
    extra fields as an index, shifting every column. Numbers with decimal points and numbers
    with decimal commas in the same rows. Both are one-line errors that say what to do:
    ``[input] separator`` / ``decimal`` in a channel map (which skip the sniffing), or an
    export with ';' between the fields or '.' decimals.

Anything other than ',' and '.' is reported in :attr:`Dialect.note` (the readers put it in
``metadata["notes"]``).
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path

from sideslip.errors import SideslipError

#: Field separators a CSV may use, and how messages name them.
SEPARATORS: dict[str, str] = {",": "','", ";": "';'", "\t": "tab"}
#: Decimal marks.
DECIMALS: tuple[str, ...] = (".", ",")
#: How much of the file the sniffing reads.
SNIFF_BYTES = 65_536
SNIFF_ROWS = 50

_DECIMAL_COMMA = re.compile(r"[+-]?\d+,\d+(?:[eE][+-]?\d+)?")
_DECIMAL_POINT = re.compile(r"[+-]?(?:\d+\.\d*|\.\d+)(?:[eE][+-]?\d+)?")
_ASK = "set [input] separator and decimal in a channel map (docs/logs.md)"


@dataclass(frozen=True, slots=True)
class Dialect:
    """How a CSV file is written.

    Parameters
    ----------
    separator : str
        Between fields: ',', ';' or a tab.
    decimal : str
        '.' or ','.
    note : str
        What was sniffed when it is not the plain ',' and '.'; empty otherwise.
    """

    separator: str = ","
    decimal: str = "."
    note: str = ""


PLAIN = Dialect()


def decimal_comma(text: str) -> bool:
    """True for a number written with a decimal comma (``-0,01``, ``1,5e-3``)."""
    return bool(_DECIMAL_COMMA.fullmatch(text.strip()))


def sniff(path: Path, separator: str | None = None, decimal: str | None = None) -> Dialect:
    """The dialect of the CSV ``path`` (module docstring); given values are taken as they are.

    Raises
    ------
    SideslipError
        A row (of the first ones) with more fields than the header, decimal points and commas
        together, a header that splits at several separators the rows do not decide between.
    """
    lines = _sample(path)
    if not lines:  # empty, binary or no header: the reader says what is wrong
        return Dialect(separator or ",", decimal or ".")
    (_, header), rows = lines[0], lines[1:]
    sniffed = []
    if separator is None:
        separator = _separator(header, rows, path)
        if separator != ",":
            sniffed.append(f"{SEPARATORS[separator]}-separated")
    width = len(_fields(header, separator))
    for number, line in rows:
        found = len(_fields(line, separator))
        if found > width:
            raise SideslipError(_too_many(path, number, found, width, separator))
    if decimal is None:
        decimal = _decimal(rows, separator, path)
        if decimal == ",":
            sniffed.append("decimal commas")
    note = ""
    if sniffed:
        note = (f"{path.name}: read as {' with '.join(sniffed)} (sniffed from the first rows; "
                f"{_ASK} if that is wrong)")
    return Dialect(separator, decimal, note)


def _sample(path: Path) -> list[tuple[int, str]]:
    """(line number, text) of the header and the first data lines; comment ('#') and blank
    lines skipped, a line cut by the sample's end dropped."""
    with open(path, "rb") as stream:
        raw = stream.read(SNIFF_BYTES)
    cut = len(raw) == SNIFF_BYTES
    try:
        text = raw.decode("utf-8-sig", errors="strict" if not cut else "ignore")
    except UnicodeDecodeError:
        return []
    lines = text.splitlines()
    if cut and lines:
        lines.pop()
    out = []
    for number, line in enumerate(lines, start=1):
        if line.strip() and not line.startswith("#"):
            out.append((number, line))
            if len(out) > SNIFF_ROWS:
                break
    return out


def _fields(line: str, separator: str) -> list[str]:
    try:
        return next(csv.reader([line], delimiter=separator), [])
    except csv.Error:
        return [line]


def _separator(header: str, rows: list[tuple[int, str]], path: Path) -> str:
    widths = {sep: len(_fields(header, sep)) for sep in SEPARATORS}
    if widths[","] > 1:
        return ","
    splitting = [sep for sep, width in widths.items() if width > 1]
    if len(splitting) <= 1:
        return splitting[0] if splitting else ","
    agree = [sep for sep in splitting
             if all(len(_fields(line, sep)) == widths[sep] for _, line in rows)]
    if len(agree) == 1:
        return agree[0]
    named = " and ".join(SEPARATORS[s] for s in splitting)
    raise SideslipError(f"{path}: cannot tell the CSV separator: the header splits at {named}; "
                        f"{_ASK}")


def _decimal(rows: list[tuple[int, str]], separator: str, path: Path) -> str:
    if separator == "," and not any('"' in line for _, line in rows):
        return "."  # unquoted ',' fields cannot hold a comma: the plain file is not scanned
    commas = points = 0
    example = ""
    for _, line in rows:
        for cell in _fields(line, separator):
            if decimal_comma(cell):
                commas += 1
                example = example or cell.strip()
            elif _DECIMAL_POINT.fullmatch(cell.strip()):
                points += 1
    if commas and points:
        raise SideslipError(f"{path}: cannot tell the decimal mark: the first rows have numbers "
                            f"with decimal points and with decimal commas ({example!r}); "
                            f"{_ASK}, or export the numbers without thousands separators")
    return "," if commas else "."


def _too_many(path: Path, number: int, found: int, width: int, separator: str) -> str:
    sep = SEPARATORS[separator]
    why = ("decimal commas with ',' also between the fields cannot be read (nor a column "
           "without a name): export with ';' between the fields or with '.' decimals"
           if separator == "," else f"a malformed row, or not {sep}-separated: {_ASK}")
    return (f"{path}: line {number} has {found} fields at {sep}, the header {width}: {why}")
