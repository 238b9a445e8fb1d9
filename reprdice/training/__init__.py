"""Every loop (imitation in :mod:`~reprdice.training.loop`, representation pre-training in
:mod:`~reprdice.training.pretraining`), the options of each job kind
(:mod:`~reprdice.training.options`), what each job does (:mod:`~reprdice.training.jobs`),
run directories and metric sinks."""

from reprdice.training.loop import RunError, train
from reprdice.training.options import (CollectOptions, EvaluateOptions, ImitateOptions,
                                       PretrainOptions)
from reprdice.training.sinks import ConsoleSink, JsonlSink, MemorySink, MetricSink, MultiSink

__all__ = ["CollectOptions", "ConsoleSink", "EvaluateOptions", "ImitateOptions", "JsonlSink",
           "MemorySink", "MetricSink", "MultiSink", "PretrainOptions", "RunError", "train"]
