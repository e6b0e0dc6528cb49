"""Run logs: one self-contained MCAP file per execution, its writer and its readers.

The package is the only place that writes or reads the files; one concept per module:

- ``channels``: the contract as constants: topics, schema names, JSON Schemas.
- ``records``: the contract's own messages as frozen dataclasses (schemas derived).
- ``foxglove``: Foxglove's well-known messages (images, poses, scene, grid) as dicts.
- ``layout``: where logs live (``run_path``, ``part_path``, ``is_complete``, ...).
- ``writer``: ``RunWriter``, through ``run-NNN.mcap.part``, renamed when complete.
- ``reader``: ``read_run`` and friends, ``RunLog``, DataFrames, ``describe``, ``verify``.
- ``recover``: rebuild a truncated or damaged log as a new file; never touches its input.
- ``mcapio``: low-level file access shared by reader and recover.

Layout::

    <out>/<scenario>/<controller>/run-NNN.mcap       complete (has /grc/summary)
    <out>/<scenario>/<controller>/run-NNN.mcap.part  being written, or left by a crash

Everything public is re-exported here: ``from grc import logs; logs.read_run(path)``.
"""

from __future__ import annotations

from grc import __version__
from grc.core.geometry import triangulate
from grc.logs import channels
from grc.logs.foxglove import IMAGE_FORMATS, JPEG_QUALITY, PNG_LEVEL, encode_image, image_bytes, polygon_entity
from grc.logs.layout import PART_SUFFIX, RUN_GLOB, completed_runs, is_complete, part_path, run_path
from grc.logs.mcapio import Source
from grc.logs.reader import (
    BASE_COLUMNS,
    STATUS_INCOMPLETE,
    SUMMARY_COLUMNS,
    RunLog,
    describe,
    read,
    read_meta,
    read_plan,
    read_run,
    read_summary,
    read_topic,
    summaries,
    verify,
)
from grc.logs.records import Meta, Plan, Replan, Step, Summary
from grc.logs.recover import recover
from grc.logs.writer import RunWriter, validate

__all__ = [
    "BASE_COLUMNS", "IMAGE_FORMATS", "JPEG_QUALITY", "PART_SUFFIX", "PNG_LEVEL", "RUN_GLOB",
    "STATUS_INCOMPLETE", "SUMMARY_COLUMNS", "Meta", "Plan", "Replan", "RunLog", "RunWriter", "Step", "Summary", "Source", "__version__", "channels",
    "completed_runs", "describe", "encode_image", "image_bytes", "is_complete", "part_path",
    "polygon_entity", "read", "read_meta", "read_plan", "read_run", "read_summary", "read_topic",
    "recover", "run_path", "summaries", "triangulate", "validate", "verify",
]
