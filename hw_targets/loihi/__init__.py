"""Loihi-style target: chip description, quantizer, mapper, bit-accurate simulator, cost model, netx I/O.

The simulator follows Lava's fixed-point CUBA LIF, Dense and Conv models (lava-nc 0.10,
lava-dl 0.6 netx) bit for bit; tests/test_loihi_lava_conformance.py checks it against Lava.
"""
