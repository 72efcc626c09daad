"""The one reader and writer of a sweep's results.jsonl and of a pile folder's piles.json.

Both are read line by line: a line that cannot be used (not UTF-8, not JSON, not a JSON object,
without the fields a consumer needs, a last line cut off by a killed run) is skipped, and all
such lines of a file are counted and named by line number in one warning on stderr (once per
process and file state); the rest is kept. Appends repair the file's tail first (a cut-off last
line is dropped, a whole one missing its newline completed) so that the new line cannot glue to
it, and are flushed and fsynced.
"""

import json
import os
import sys
from pathlib import Path

from pile_retrieval.models.files import written_whole

# The fields every results line carries (key_of reads them).
RESULT_FIELDS = ("scenario", "planner", "trial")
# The fields every piles.json row carries (report.pile_info reads them).
PILE_FIELDS = ("file", "seed", "index")
# Damaged lines named in a warning; more are counted.
NAMED = 8

_warned: set = set()


def warn_once(text: str) -> None:
    """Prints `warning: text` on stderr, once per process."""
    if text not in _warned:
        _warned.add(text)
        print(f"warning: {text}", file=sys.stderr)


def _damage_warning(path, bad: list, what: str, unit: str = "line") -> None:
    """One warning naming the damaged lines (or rows) [(number, why)] of a file."""
    if not bad:
        return
    named = ", ".join(f"{unit} {n} ({why})" for n, why in bad[:NAMED])
    more = f" and {len(bad) - NAMED} more" if len(bad) > NAMED else ""
    warn_once(
        f"{path}: {len(bad)} damaged {unit}{'s' if len(bad) > 1 else ''} skipped, the "
        f"other {what} kept: {named}{more}"
    )


def _missing(row: dict, fields) -> str:
    for f in fields:
        if f not in row:
            return f"no {f!r}"
    return ""


def _valid_result(r: dict) -> str:
    """Why a parsed results line is unusable ('' if it is usable)."""
    why = _missing(r, RESULT_FIELDS)
    if why:
        return why
    if not isinstance(r["scenario"], str) or not isinstance(r["planner"], str):
        return "scenario and planner must be strings"
    if isinstance(r["trial"], bool) or not isinstance(r["trial"], int):
        return f"trial {r['trial']!r} is not an integer"
    return ""


def read_lines(path) -> tuple:
    """([(line number, dict)] of a JSON-lines file's usable objects, [(line number, why)] of
    the others); a missing file holds none."""
    p = Path(path)
    if not p.is_file():
        return [], []
    data = p.read_bytes()
    rows, bad = [], []
    lines = data.split(b"\n")
    for n, raw in enumerate(lines, 1):
        if not raw.strip():
            continue
        last = n == len(lines)  # no newline after it: a write that did not finish
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as e:
            bad.append((n, f"byte 0x{raw[e.start]:02x} is not UTF-8"))
            continue
        try:
            row = json.loads(text)
        except json.JSONDecodeError:
            bad.append((n, "cut off" if last else "not JSON"))
            continue
        if not isinstance(row, dict):
            bad.append((n, f"{type(row).__name__}, not an object"))
            continue
        rows.append((n, row))
    return rows, bad


def load_results(path) -> list:
    """The usable results of a results.jsonl (empty if missing); damaged lines are skipped and
    named in one warning. A later line with the same content_key replaces an earlier one."""
    rows, bad = read_lines(path)
    by_key: dict = {}
    for n, r in rows:
        why = _valid_result(r)
        if why:
            bad.append((n, why))
            continue
        by_key[content_key(r)] = r
    _damage_warning(path, sorted(bad), "results")
    return list(by_key.values())


def damaged_lines(path) -> list:
    """The raw bytes of a results.jsonl's lines that load_results skips."""
    rows, bad = read_lines(path)
    numbers = {n for n, _ in bad} | {n for n, r in rows if _valid_result(r)}
    if not numbers:
        return []
    lines = Path(path).read_bytes().split(b"\n")
    return [lines[n - 1] for n in sorted(numbers)]


def content_key(r: dict) -> tuple:
    """(scenario name, planner, trial, scenario hash or None for a line written before results
    carried one)."""
    return (r["scenario"], r["planner"], int(r["trial"]), r.get("scenario_hash"))


def _repair_tail(f) -> None:
    """Makes a file opened "r+b" end with a newline: a cut-off last line is dropped, a whole
    JSON last line without its newline is completed."""
    end = f.seek(0, os.SEEK_END)
    if end == 0:
        return
    f.seek(end - 1)
    if f.read(1) == b"\n":
        return
    start = end
    while start > 0:  # back to the byte after the last newline
        step = min(4096, start)
        f.seek(start - step)
        chunk = f.read(step)
        k = chunk.rfind(b"\n")
        if k >= 0:
            start = start - step + k + 1
            break
        start -= step
    f.seek(start)
    tail = f.read()
    try:
        json.loads(tail.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        f.truncate(start)
        return
    f.seek(0, os.SEEK_END)
    f.write(b"\n")


def append_line(path, row: dict) -> None:
    """Appends one JSON line, the tail repaired first (_repair_tail), flushed and fsynced."""
    p = Path(path)
    p.touch(exist_ok=True)
    with open(p, "r+b") as f:
        _repair_tail(f)
        f.seek(0, os.SEEK_END)
        f.write((json.dumps(row) + "\n").encode("utf-8"))
        f.flush()
        os.fsync(f.fileno())


def write_lines(path, rows: list) -> None:
    """Rewrites a JSON-lines file with `rows`, atomically (a temporary file, fsynced, renamed)."""
    with written_whole(path) as tmp, open(tmp, "w", encoding="utf-8") as f:
        f.write("".join(json.dumps(r) + "\n" for r in rows))
        f.flush()
        os.fsync(f.fileno())


# ------------------------------------------------------------------------------------------------
# piles.json: a JSON array, one row per line (still one JSON document for other readers).


def piles_json_text(rows: list) -> str:
    """piles.json's text: a JSON array with one row per line."""
    return "[\n" + ",\n".join(json.dumps(r) for r in rows) + "\n]\n"


def _valid_pile(row: dict) -> str:
    why = _missing(row, PILE_FIELDS)
    if why:
        return why
    if not isinstance(row["file"], str):
        return "file is not a string"
    for f in ("seed", "index"):
        if isinstance(row[f], bool) or not isinstance(row[f], int):
            return f"{f} {row[f]!r} is not an integer"
    return ""


def read_piles_json(path) -> list:
    """The usable rows of a piles.json (empty if missing). A whole JSON array is read row by
    row (a row without the fields is skipped); a damaged file is read line by line: each
    object that starts a line is parsed on its own (a row spans several lines in files written
    with an indent). Skipped rows are named by their row or line in one warning."""
    p = Path(path)
    if not p.is_file():
        return []
    data = p.read_bytes()
    try:
        whole = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        whole = None
    if isinstance(whole, list):
        rows, bad = [], []
        for k, row in enumerate(whole, 1):
            why = _valid_pile(row) if isinstance(row, dict) else "not an object"
            if why:
                bad.append((k, why))
            else:
                rows.append(row)
        _damage_warning(path, bad, "rows", unit="row")
        return rows
    return _piles_by_line(path, data)


def _piles_by_line(path, data: bytes) -> list:
    text = data.decode("utf-8", errors="replace")
    bad_bytes = set()  # lines holding a byte that is not UTF-8
    for n, raw in enumerate(data.split(b"\n"), 1):
        try:
            raw.decode("utf-8")
        except UnicodeDecodeError:
            bad_bytes.add(n)
    decoder = json.JSONDecoder()
    rows, bad = [], []
    starts, pos = [], 0
    for n, line in enumerate(text.split("\n"), 1):
        starts.append((n, pos, line))
        pos += len(line) + 1
    resume = 0  # the offset past the last row parsed
    in_bad = False  # the lines after a row that failed belong to it
    for n, offset, line in starts:
        stripped = line.strip().lstrip("[").strip()
        if offset < resume or stripped in ("", "]", "],"):
            continue
        if not stripped.startswith("{"):
            if not in_bad:
                bad.append((n, "not a row"))
            continue
        at = offset + line.index("{")
        try:
            row, end = decoder.raw_decode(text, at)
        except json.JSONDecodeError:
            last = text.find("{", at + 1) < 0  # no row starts after it
            bad.append((n, "cut off" if last and not text.rstrip().endswith("]") else "not JSON"))
            in_bad = True
            continue
        in_bad = False
        spanned = text.count("\n", at, end)
        if any(k in bad_bytes for k in range(n, n + spanned + 1)):
            bad.append((n, "not UTF-8"))
        else:
            why = _valid_pile(row) if isinstance(row, dict) else "not an object"
            if why:
                bad.append((n, why))
            else:
                rows.append(row)
        resume = end
    _damage_warning(path, bad, "rows")
    return rows
