"""The benchmarks' ``--readme`` option, one way for all (``make bench``, ``bench-e2e``,
``bench-scale``): a README block between ``<!-- name:start -->`` and ``<!-- name:end -->`` is
checked before the benchmark runs (no block: one error line, exit 2), and rewritten after it
with what it measured, stamped with the code that ran.  The helpers live in the repository's
``pipelines`` package (``pipelines.readme``, ``pipelines.jsonio``), so ``--readme`` works from
the repository only."""
from __future__ import annotations

import io
import os
import sys
import time
from contextlib import contextmanager, redirect_stdout


def prepare(readme, name, prog):
    """The code label for the stamp if ``readme`` has the block ``name``; else None, with the
    reason printed to stderr as one line starting with ``prog``."""
    try:
        from pipelines.jsonio import code_version, commit_label
        from pipelines.readme import ReadmeError, check
    except ImportError:
        print(f"{prog}: --readme needs the repository's pipelines package (run from the "
              "repository root)", file=sys.stderr)
        return None
    try:
        check(readme, name)
    except ReadmeError as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return None
    return commit_label(code_version())


def write(readme, name, block, prog) -> int:
    """Rewrite the block; 0, or 2 with one error line."""
    from pipelines.readme import ReadmeError, replace_block
    try:
        path = replace_block(readme, name, block)
    except ReadmeError as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return 2
    print(f"{prog}: wrote the {name} block of {path}")
    return 0


def stamp(prog, code) -> str:
    """``Written by `make prog` (code …, date, CPUs, load average at the end)``."""
    return (f"Written by `make {prog}` (code {code}, {time.strftime('%Y-%m-%d')}, {os.cpu_count()} "
            f"CPUs, load average {os.getloadavg()[0]:.2f} at the end)")


@contextmanager
def tee():
    """Print as usual and keep the text: ``with tee() as buf: ...; buf.getvalue()``."""
    buf, out = io.StringIO(), sys.stdout

    class Tee(io.TextIOBase):
        def write(self, t):
            out.write(t)
            return buf.write(t)

        def flush(self):
            out.flush()

    with redirect_stdout(Tee()):
        yield buf
