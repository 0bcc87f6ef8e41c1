"""Readers: engine files -> :class:`cg.Frame` (nothing engine-specific past this package)."""
from .errors import DumpError
from .liggghts import (
    KNOWN_PAIR_LAYOUTS, KNOWN_WALL_LAYOUTS, PAIR_KEYWORDS, WALL_KEYWORDS, Layout, Snapshot,
    WallLog, contact_layout, expand_paths, info, iter_dump, iter_dump_custom, iter_dump_local,
    iter_frames, list_step_files, list_steps, read_dump, read_dump_custom, read_dump_local, read_frame,
    read_wall_log,
)

__all__ = [
    "DumpError", "Layout", "Snapshot", "WallLog", "PAIR_KEYWORDS", "WALL_KEYWORDS",
    "KNOWN_PAIR_LAYOUTS", "KNOWN_WALL_LAYOUTS", "contact_layout", "expand_paths", "info",
    "iter_dump", "iter_dump_custom", "iter_dump_local", "iter_frames", "list_step_files", "list_steps",
    "read_dump", "read_dump_custom", "read_dump_local", "read_frame", "read_wall_log",
]
from . import yade
from .yade import iter_frames as iter_yade_frames, read_frame as read_yade_frame

__all__ += ["yade", "iter_yade_frames", "read_yade_frame"]
from . import registry

__all__ += ["registry"]
