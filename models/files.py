"""Files written whole: a cache or results file that parallel workers write and read must never
be seen half-written."""

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def written_whole(path, suffix: str = "") -> Iterator[Path]:
    """The path to write instead of `path` (this process's own, in the same folder, ending in
    `suffix` for writers that go by the extension); renamed over `path` when the block ends
    without an error, removed when it raises."""
    p = Path(path)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp{suffix}")
    try:
        yield tmp
        os.replace(tmp, p)
    finally:
        tmp.unlink(missing_ok=True)
