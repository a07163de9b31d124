"""Place a `QNetwork` on Loihi cores and the tile mesh; say what each core holds.

Partition: each layer's neurons are cut into contiguous groups of a permutation (conv layers in
[H, W, C] order, so a core holds all channels of a patch of positions and its receptive field
stays small; dense layers in index order). The group size is the largest of a fixed ladder
(1024, 896, ... 1) for which every core of the layer fits:
- neurons <= 1,024; fan-in axons (distinct presynaptic neurons with a nonzero weight into the core)
  <= 4,096; synaptic memory <= 16,384 x 64 bits, counted as nengo-loihi's SynapseConfig.bits_per_axon
  does: per input axon, groups of up to 64 synapses of (weight bits + index bits) plus a 10-bit header,
  each group rounded up to 64-bit words. Convolution weights are stored per connection (not shared).
- fan-out axons: a neuron needs one output axon per destination core; the sum over a core's neurons
  <= 4,096. A layer whose cores exceed it is cut finer until it fits.
Placement: cores are numbered in layer order and laid row-major onto tiles of 4 cores, 8 x 4 tiles per
chip (SANA-FE's Loihi mesh), chips side by side east-west. Messages use dimension-order routing (x then y):
|dx| east-west hops, |dy| north-south hops, plus one chip-to-chip crossing per chip boundary passed.
Input spikes come from the host and are counted as one message per destination core, with no hops.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from hw_targets.errors import TargetError
from hw_targets.loihi.chip import LIMITS, ChipLimits
from hw_targets.loihi.layers import QLayer, QNetwork

GROUP_LADDER = (1024, 896, 768, 640, 512, 448, 384, 320, 256, 192, 160, 128, 96, 64, 48, 32, 24, 16, 12, 8,
                6, 4, 3, 2, 1)


def connectivity(layer: QLayer) -> sp.csr_matrix:
    """Nonzero synapses as a 0/1 matrix [n_in, n_out] (inputs and outputs in flat [C, H, W] order)."""
    if layer.kind == "identity":
        return sp.identity(layer.n_out, dtype=np.int32, format="csr")
    if layer.kind == "dense":
        return sp.csr_matrix((np.asarray(layer.weight).T != 0).astype(np.int32))
    cin, h, w = layer.input_shape
    cout, ho, wo = layer.output_shape
    cg_in, kh, kw = layer.weight.shape[1:]
    cg_out = cout // layer.groups
    (sh, sw), (ph, pw), (dh, dw) = layer.stride, layer.padding, layer.dilation
    co, yo, xo, ci, ky, kx = np.meshgrid(np.arange(cout), np.arange(ho), np.arange(wo), np.arange(cg_in),
                                         np.arange(kh), np.arange(kw), indexing="ij", sparse=False)
    nonzero = layer.weight[co, ci, ky, kx] != 0
    yi = yo * sh - ph + ky * dh
    xi = xo * sw - pw + kx * dw
    cin_abs = (co // cg_out) * cg_in + ci
    ok = nonzero & (yi >= 0) & (yi < h) & (xi >= 0) & (xi < w)
    rows = (cin_abs * h + yi) * w + xi
    cols = (co * ho + yo) * wo + xo
    return sp.csr_matrix((np.ones(int(ok.sum()), np.int32), (rows[ok], cols[ok])), shape=(cin * h * w, cout * ho * wo))


def synapse_bits(counts: np.ndarray, bits_per_synapse: int, limits: ChipLimits = LIMITS) -> np.ndarray:
    """Memory bits for input axons with `counts` synapses each (nengo-loihi's bits_per_axon)."""
    counts = np.asarray(counts, np.int64)
    return _bits_vec(counts, np.full(counts.shape, bits_per_synapse, np.int64), limits)


def neuron_order(layer: QLayer) -> np.ndarray:
    if layer.kind == "conv" or (layer.kind == "identity" and len(layer.output_shape) == 3):
        c, h, w = layer.output_shape
        return np.arange(c * h * w).reshape(c, h, w).transpose(1, 2, 0).reshape(-1)
    return np.arange(layer.n_out)


@dataclass
class LayerMap:
    """Where one layer's neurons live and how its input synapses fall onto its cores."""

    name: str
    order: np.ndarray            # neuron permutation; core j holds order[bounds[j]:bounds[j+1]]
    bounds: np.ndarray           # int [cores + 1]
    first_core: int              # global index of the layer's first core
    core_of: np.ndarray          # global core index of every neuron (flat [C, H, W] order)
    counts: sp.csr_matrix        # synapses from each input neuron into each of the layer's cores [n_in, cores]
    fan_in: np.ndarray           # per core
    memory_bits: np.ndarray      # per core
    neurons: np.ndarray          # per core
    synapses: int
    fan_out: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))   # per core

    @property
    def cores(self) -> int:
        return len(self.bounds) - 1


@dataclass
class Routes:
    """Messages a spike of each presynaptic neuron sends into one layer (per source neuron)."""

    messages: np.ndarray         # destination cores
    local: np.ndarray            # of which in the source's own tile
    hops_ew: np.ndarray
    hops_ns: np.ndarray
    hops_chip: np.ndarray
    max_ew: np.ndarray           # longest route of the neuron's messages, per axis (for latency)
    max_ns: np.ndarray
    max_chip: np.ndarray


@dataclass
class Mapping:
    layers: list[LayerMap]
    routes: list[Routes]         # routes[k]: spikes into layer k (k = 0: from the host)
    total_cores: int
    chips: int
    limits: ChipLimits

    def core_xy(self, core: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return core_position(np.asarray(core), self.limits)


def core_position(core: np.ndarray, limits: ChipLimits = LIMITS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(global tile x, tile y, chip) of global core indices."""
    per_chip = limits.tiles_x * limits.tiles_y * limits.cores_per_tile
    chip = core // per_chip
    tile = (core % per_chip) // limits.cores_per_tile
    return chip * limits.tiles_x + tile % limits.tiles_x, tile // limits.tiles_x, chip


def _partition(layer: QLayer, conn: sp.csr_matrix, order: np.ndarray, size: int, limits: ChipLimits):
    n = layer.n_out
    bounds = np.append(np.arange(0, n, size), n)
    core_local = np.empty(n, np.int64)
    core_local[order] = np.arange(n) // size
    onehot = sp.csr_matrix((np.ones(n, np.int32), (np.arange(n), core_local)), shape=(n, len(bounds) - 1))
    counts = (conn @ onehot).tocsc()
    fan_in = np.diff(counts.indptr)
    neurons = np.diff(bounds)
    idx_bits = np.maximum(6, np.ceil(np.log2(np.maximum(neurons, 2))).astype(np.int64))
    col = np.repeat(np.arange(counts.shape[1]), np.diff(counts.indptr))
    per_syn = limits.weight_bits + idx_bits[col]
    bits = np.zeros(counts.shape[1], np.int64)
    np.add.at(bits, col, _bits_vec(counts.data, per_syn, limits))
    return bounds, core_local, counts.tocsr(), fan_in, bits, neurons


def _bits_vec(counts: np.ndarray, per_syn: np.ndarray, limits: ChipLimits) -> np.ndarray:
    g, word, head = limits.synapse_group_size, limits.synapse_word_bits, limits.synapse_group_header_bits
    full, rem = counts // g, counts % g
    full_bits = -word * (-(g * per_syn + head) // word)
    rem_bits = -word * (-(rem * per_syn + head) // word)
    return full * full_bits + np.where(rem > 0, rem_bits, 0)


def _fits(fan_in, bits, limits) -> bool:
    return bool(fan_in.max() <= limits.fan_in_axons_per_core and bits.max() <= limits.synapse_memory_bits)


def map_network(net: QNetwork, limits: ChipLimits = LIMITS, max_chips: int | None = None) -> Mapping:
    """Partition and place `net`; TargetError naming the layer, the limit and both numbers if it cannot fit."""
    max_chips = limits.max_chips if max_chips is None else max_chips
    conns = [connectivity(layer) for layer in net.layers]
    orders = [neuron_order(layer) for layer in net.layers]
    sizes = []
    parts = []
    for layer, conn, order in zip(net.layers, conns, orders):
        part = None
        for size in GROUP_LADDER:
            if size > limits.neurons_per_core:
                continue
            part = _partition(layer, conn, order, size, limits)
            if _fits(part[3], part[4], limits):
                break
        else:
            fan_in, bits = part[3], part[4]
            if fan_in.max() > limits.fan_in_axons_per_core:
                raise TargetError(f"layer {layer.name!r}: one neuron has {int(fan_in.max())} input axons, "
                                  f"a core takes at most {limits.fan_in_axons_per_core} (fan-in limit)")
            raise TargetError(f"layer {layer.name!r}: one neuron needs {int(bits.max())} bits of synaptic "
                              f"memory, a core has {limits.synapse_memory_bits} bits")
        sizes.append(size)
        parts.append(part)
    # Fan-out: a neuron of layer k needs one output axon per destination core in layer k + 1.
    changed = True
    while changed:
        changed = False
        for k in range(len(net.layers) - 1):
            dest = (parts[k + 1][2] > 0).astype(np.int64)
            per_neuron = np.asarray(dest.sum(axis=1)).ravel()                 # [n_out of layer k]
            local = parts[k][1]
            fan_out = np.bincount(local, weights=per_neuron, minlength=len(parts[k][0]) - 1)
            if fan_out.max() > limits.fan_out_axons_per_core:
                smaller = [s for s in GROUP_LADDER if s < sizes[k]]
                if not smaller:
                    raise TargetError(f"layer {net.layers[k].name!r}: one neuron needs {int(fan_out.max())} "
                                      f"output axons, a core has {limits.fan_out_axons_per_core} (fan-out limit)")
                sizes[k] = smaller[0]
                parts[k] = _partition(net.layers[k], conns[k], orders[k], sizes[k], limits)
                changed = True
    layer_maps = []
    first = 0
    capacity = max_chips * limits.cores_per_chip
    for k, (layer, part) in enumerate(zip(net.layers, parts)):
        bounds, local, counts, fan_in, bits, neurons = part
        cores = len(bounds) - 1
        if first + cores > capacity:
            raise TargetError(f"layer {layer.name!r}: the network needs {first + cores} cores up to this layer, "
                              f"{max_chips} chip(s) hold {capacity} (cores limit)")
        layer_maps.append(LayerMap(name=layer.name, order=orders[k], bounds=bounds, first_core=first,
                                   core_of=local + first, counts=counts, fan_in=fan_in, memory_bits=bits,
                                   neurons=neurons, synapses=int(conns[k].nnz)))
        first += cores
    for k in range(len(layer_maps)):
        if k + 1 < len(layer_maps):
            dest = (layer_maps[k + 1].counts > 0).astype(np.int64)
            per_neuron = np.asarray(dest.sum(axis=1)).ravel()
        else:
            per_neuron = np.ones(net.layers[k].n_out)                        # one axon to the host each
        layer_maps[k].fan_out = np.bincount(layer_maps[k].core_of - layer_maps[k].first_core,
                                            weights=per_neuron, minlength=layer_maps[k].cores).astype(np.int64)
    routes = [_routes(None if k == 0 else layer_maps[k - 1], layer_maps[k], limits)
              for k in range(len(layer_maps))]
    chips = int(-(-first // limits.cores_per_chip))
    return Mapping(layers=layer_maps, routes=routes, total_cores=first, chips=chips, limits=limits)


def _routes(source: LayerMap | None, target: LayerMap, limits: ChipLimits) -> Routes:
    pairs = (target.counts > 0).tocoo()
    n_src = target.counts.shape[0]
    src, dst = pairs.row, pairs.col + target.first_core

    def per_source(values: np.ndarray, how: str = "sum") -> np.ndarray:
        if how == "sum":
            return np.bincount(src, weights=values, minlength=n_src).astype(np.int64)
        out = np.zeros(n_src, np.int64)
        np.maximum.at(out, src, values.astype(np.int64))
        return out

    messages = per_source(np.ones(len(src)))
    if source is None:                   # host input: delivered to each destination core, no hops
        zero = np.zeros(n_src, np.int64)
        return Routes(messages, messages.copy(), zero, zero, zero, zero, zero, zero)
    sx, sy, sc = core_position(source.core_of[src], limits)
    dx, dy, dc = core_position(dst, limits)
    ew, ns, chip = np.abs(sx - dx), np.abs(sy - dy), np.abs(sc - dc)
    same_tile = (ew == 0) & (ns == 0)
    return Routes(messages, per_source(same_tile.astype(np.float64)), per_source(ew), per_source(ns),
                  per_source(chip), per_source(ew, "max"), per_source(ns, "max"), per_source(chip, "max"))


def core_table(net: QNetwork, mapping: Mapping) -> list[dict]:
    """One row per core: layer, position, neurons, fan-in, fan-out, synapses, memory use."""
    rows = []
    lim = mapping.limits
    for layer, lm in zip(net.layers, mapping.layers):
        syn_per_core = np.asarray(lm.counts.sum(axis=0)).ravel()
        for j in range(lm.cores):
            core = lm.first_core + j
            x, y, chip = (int(v) for v in core_position(np.asarray(core), lim))
            rows.append({"core": core, "layer": layer.name, "chip": chip, "tile_x": x, "tile_y": y,
                         "neurons": int(lm.neurons[j]), "fan_in": int(lm.fan_in[j]), "fan_out": int(lm.fan_out[j]),
                         "synapses": int(syn_per_core[j]), "memory_bits": int(lm.memory_bits[j]),
                         "neurons_use": lm.neurons[j] / lim.neurons_per_core,
                         "fan_in_use": lm.fan_in[j] / lim.fan_in_axons_per_core,
                         "fan_out_use": lm.fan_out[j] / lim.fan_out_axons_per_core,
                         "memory_use": lm.memory_bits[j] / lim.synapse_memory_bits})
    return rows
