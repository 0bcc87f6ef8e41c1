"""Blocks of README.md that code writes: the text between ``<!-- NAME:start -->`` and
``<!-- NAME:end -->`` is replaced, atomically, by what a pipeline measured, so that the
README's numbers are always ones the code produced (Table 1, the wheel runs)."""
from __future__ import annotations

from pathlib import Path

from cg.vtk import atomic_path


class ReadmeError(Exception):
    """The README cannot be read or lacks the block's markers (one line names the file)."""


def markers(name):
    return f"<!-- {name}:start -->", f"<!-- {name}:end -->"


def check(readme, name) -> str:
    """The text of ``readme``, which must hold the ``name`` block's markers once each, in order
    (ReadmeError otherwise): callers check before long work whose result goes there."""
    readme = Path(readme)
    start, end = markers(name)
    try:
        text = readme.read_text()
    except OSError as e:
        raise ReadmeError(f"{readme}: cannot read ({e.strerror or e})") from None
    i, j = text.find(start), text.find(end)
    if i < 0 or j < 0 or j < i or text.count(start) != 1 or text.count(end) != 1:
        raise ReadmeError(f"{readme}: needs exactly one '{start}' followed by one '{end}'")
    return text


def replace_block(readme, name, block):
    """Replace the text between the ``name`` markers of ``readme`` by ``block``; the file is
    rewritten (temp name, then rename) only when the text changes."""
    readme = Path(readme)
    start, end = markers(name)
    text = check(readme, name)
    i, j = text.find(start), text.find(end)
    new = text[: i + len(start)] + "\n" + block.rstrip("\n") + "\n" + text[j:]
    if new != text:
        with atomic_path(readme) as tmp:
            Path(tmp).write_text(new)
    return readme
