"""Every loop (imitation in :mod:`~reprdice.training.loop`, representation pre-training in
:mod:`~reprdice.training.pretraining`), run directories and metric sinks."""

from reprdice.training.loop import RunConfig, RunError, train
from reprdice.training.sinks import ConsoleSink, JsonlSink, MemorySink, MetricSink, MultiSink

__all__ = ["ConsoleSink", "JsonlSink", "MemorySink", "MetricSink", "MultiSink", "RunConfig",
           "RunError", "train"]
