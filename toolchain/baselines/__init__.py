"""CPU/GPU baselines: the same models the neuromorphic targets run, exported to ONNX, timed on
onnxruntime and torch eager, their operations counted and their energy modelled.

Modules, one job each:
- `inputs`: the input tensor a checkpoint's model takes ([N, T, C, H, W]) and sample data for it;
- `onnx_export`: torch dynamo export with a dynamic batch dimension, onnxruntime agreement check;
- `timing`: warm-up, then median / p90 / throughput of repeated runs (measured, with the machine);
- `op_count`: MACs, spike-driven accumulates, parameters and bytes moved per inference;
- `energy`: per-operation energy from Horowitz (ISSCC 2014), compute-only and with memory (modelled);
- `run`: all of the above for one checkpoint, as `hw_targets.counters.CounterRecord`s.
"""
