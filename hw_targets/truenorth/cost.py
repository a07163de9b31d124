"""Counters of a simulated batch -> the shared per-inference counter record, with modelled energy.

Energy per inference (all modelled, from the preset's constants, see chip.py):
    synaptic  = e_syn * synaptic events          (crossbar synapses reached by spikes, incl. bias axons)
    hops      = e_hop * mesh hops                (spike packets x hops, host packets included)
    static    = P_static * chips * ticks * tick_s
Latency per inference: (T + sum of layer delays) ticks x 1 ms (real-time tick, Merolla 2014):
with the mapper's one-tick delays the last frame needs L - 1 extra ticks to cross L layers.
"""

from __future__ import annotations

import numpy as np

from hw_targets.counters import CounterRecord, Figure, LayerCounts
from hw_targets.truenorth.chip import EnergyPreset
from hw_targets.truenorth.mapping import CoreNetwork
from hw_targets.truenorth.simulator import CoreRun


def counter_record(net: CoreNetwork, run: CoreRun, samples: int, timesteps: int, preset: EnergyPreset,
                   model: str = "") -> CounterRecord:
    """Per-inference counts (batch sums / samples), per layer and in total, with energy and latency."""
    n = max(1, samples)
    stats = {s["layer"]: s for s in net.layer_stats}
    layers = []
    e_syn = preset.energy_per_synaptic_event_j
    e_hop = preset.energy_per_hop_j
    for li, name in enumerate(net.layer_names):
        syn = float(run.synaptic_events[li]) / n
        hops = float(run.hops[li]) / n
        updates = float(run.neuron_updates[li]) / n
        active = float(run.neuron_updates_active[li]) / n
        layers.append(LayerCounts(
            name=name, neurons=int(stats[name]["neurons_hardware"]), synapses=int(stats[name]["synapses"]),
            synaptic_ops=syn, acs=syn, spikes_out=float(run.spikes[li]) / n,
            neuron_updates_active=active, neuron_updates_inactive=updates - active, hops=hops,
            cores=int(stats[name]["cores"]), energy_j=e_syn * syn + e_hop * hops))
    syn_total = float(np.sum(run.synaptic_events)) / n
    hop_total = float(np.sum(run.hops)) / n
    latency_s = run.ticks * net.chip.tick_s
    static = preset.static_power_w * net.chips * latency_s
    breakdown = {"synaptic_j": e_syn * syn_total, "hops_j": e_hop * hop_total, "static_j": static}
    energy = Figure(value=float(sum(breakdown.values())), unit="J", kind="modelled",
                    source=f"preset {preset.name}: {preset.source}", breakdown=breakdown)
    latency = Figure(value=latency_s, unit="s", kind="modelled",
                     source=f"{run.ticks} ticks (T={timesteps} + {run.ticks - timesteps} ticks of layer delays) x "
                            f"{net.chip.tick_s * 1e3:g} ms real-time tick (Merolla et al. 2014)",
                     breakdown={"ticks": float(run.ticks)})
    summary = net.summary()
    resources = {"cores": float(net.n_cores), "chips": float(net.chips),
                 "chips_needed": float(summary["chips_needed"]),
                 "neuron_copies": float(summary["neuron_copies"]), "neurons_hardware": float(summary["neurons_hardware"]),
                 "synapses": float(summary["synapses"]), "crossbar_use": float(summary["crossbar_use"]),
                 "axons_used": float(summary["axons_used"])}
    extra = {"host_packets_per_inference": run.host_packets / n, "potential_saturations": run.saturations,
             "preset_notes": preset.notes,
             "spike_rate_per_neuron_tick": float(np.sum(run.spikes)) / max(1.0, float(np.sum(run.neuron_updates)))}
    return CounterRecord(target="truenorth", model=model, samples=samples, timesteps=timesteps, layers=layers,
                         energy=energy, latency=latency, preset=preset.name, resources=resources, extra=extra)
