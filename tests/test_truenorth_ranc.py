"""Cross-check against the open RANC simulator (UA-RCL/RANC) when its binary is available.

`make test` builds it from $SNN_DEPLOY_SHARED/ranc (UA-RCL/RANC's simulator/) into ~/.cache/snn-deploy and points
SNN_DEPLOY_RANC_SIM at `ranc_sim` (`make ranc-sim`); without a binary this test is skipped.
"""

import os
import subprocess

import numpy as np
import pytest

from hw_targets.truenorth.export import build_network
from hw_targets.truenorth.ranc import write_ranc
from hw_targets.truenorth.simulator import simulate_cores
from truenorth_nets import random_graph

RANC = os.environ.get("SNN_DEPLOY_RANC_SIM")


def read_ranc_output(path, outputs: int) -> np.ndarray:
    rows = [line.split() for line in open(path, encoding="utf-8-sig").read().splitlines() if line.strip()]
    return np.array([[int(v) for v in row[:outputs]] for row in rows], dtype=bool)


@pytest.mark.skipif(not RANC, reason="set SNN_DEPLOY_RANC_SIM to a built RANC ranc_sim binary (make ranc-sim)")
@pytest.mark.parametrize("seed", [0, 1, 3, 5])
def test_ranc_gives_our_output_spikes(tmp_path, seed):
    net, _ = build_network(random_graph(seed, bias=bool(seed % 2)))
    t_steps = 4
    x = np.random.default_rng(seed).random((1, t_steps, 72)) < 0.4
    write_ranc(net, tmp_path, x[0])
    ticks = t_steps + net.depth
    subprocess.run([RANC, "-i", str(tmp_path / "ranc_input.json"), "-o", str(tmp_path / "out.txt"),
                    "-c", str(tmp_path / "ranc_config.json"), "--ticks", str(ticks)],
                   check=True, capture_output=True, timeout=60)
    got = read_ranc_output(tmp_path / "out.txt", net.layer_sizes[-1])
    ours = simulate_cores(net, x, record_layers=False).output_spikes[0]
    # RANC reports an output one tick after the neuron fires (the output bus is one more hop).
    assert np.array_equal(got[net.depth:net.depth + t_steps], ours)
    assert ours.any()                      # the comparison is not between two silent networks
