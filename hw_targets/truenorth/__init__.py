"""TrueNorth-style target: 256 x 256 binary crossbar cores, four axon types, integer neurons.

Modules, one job each: `chip` (frozen description and energy presets, every number with its
source), `neuron` (Cassidy 2013 neuron step), `intgraph` (the unmapped integer layer graph),
`quantize` (NIR graph -> integer layer graph), `mapping` (integer layers -> cores on the mesh),
`simulator` (tick-based integer simulation of the cores and of the integer graph), `cost`
(counters -> modelled energy and latency), `config_io` (the core configuration file), `ranc`
(RANC simulator input files), `export` (`export_target`) and `run` (`simulate_dir`).
No module imports torch. Documentation: docs/truenorth.md.
"""
