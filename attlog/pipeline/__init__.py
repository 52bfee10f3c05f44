"""`attlog run` as Python functions: read → estimate → write → plot. No printing here.

A run is a stream of chunks (sources.LogSource → estimate.EstimateStream → chunks.EstimateChunk),
each written (outputs.TableSink), counted (summary.SummaryCounts) and decimated for the figures
(figures.FigureSink) as it comes, so that memory does not grow with the log (docs/ekf.md §Logs
larger than memory); --smooth streams too, in three passes (estimate.smoothed_stream). An
estimate held in memory (estimate(), the Python API, and runs with --tune or .mcap output) goes
through the same sinks as one or a few chunks (Estimate.pieces).

Modules, in the order a run uses them:

* ``sources``: where a run gets a log from, chunk by chunk, with the whole log's statistics;
* ``estimate``: the EKF, smoother and single-source attitudes (Estimate, EstimateStream);
* ``chunks``: EstimateChunk, the piece of an estimate the sinks receive;
* ``outputs``: the output table or MCAP file, its metadata and column selection, output names;
* ``figures``: the Fig. 5 / Fig. 6-style figures' decimated data;
* ``summary``: RunSummary, the counts `attlog run` prints;
* ``compose``: run(), the stages composed.

This package sits above io, calibration, estimation, report and simulation and composes them;
only the CLI, the batch runner and the Python API import it.
"""
from __future__ import annotations

from .chunks import EstimateChunk
from .compose import STAGES, run
from .estimate import Estimate, EstimateStream, estimate, estimate_stream, smoothed_stream
from .figures import FigureSink, figure_sink, plot_paths, write_plots
from .outputs import (
    STEM_SUFFIXES,
    WRITE_ROWS,
    TableSink,
    check_columns,
    default_output_path,
    output_metadata,
    output_stem,
    run_metadata,
    write_outputs,
)
from .summary import RunSummary, SummaryCounts, summarize

__all__ = [
    "STAGES",
    "STEM_SUFFIXES",
    "WRITE_ROWS",
    "Estimate",
    "EstimateChunk",
    "EstimateStream",
    "FigureSink",
    "RunSummary",
    "SummaryCounts",
    "TableSink",
    "check_columns",
    "default_output_path",
    "estimate",
    "estimate_stream",
    "figure_sink",
    "output_metadata",
    "output_stem",
    "plot_paths",
    "run",
    "run_metadata",
    "smoothed_stream",
    "summarize",
    "write_outputs",
    "write_plots",
]
