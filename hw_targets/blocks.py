"""The walk every target's quantizer starts from: a feed-forward NIR chain cut into synapse -> neuron blocks.

A chip layer is one synaptic operation (Conv2d, Affine, Linear) followed by one neuron population.
Between a neuron and the next synapse a chain may hold nodes that only reshape or pool (Flatten,
SumPool2d, AvgPool2d); a target says which it takes, and folds them into the block they precede.
Every error names the node at fault and what the target expected instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import nir
from hw_targets import nir_io
from hw_targets.errors import TargetError
from hw_targets.geometry import int_tuple

SYNAPSE_TYPES = ("Conv2d", "Affine", "Linear")
Named = tuple[str, nir.NIRNode]
Shape = tuple[int, ...]


class BlockShape:
    """Sizes of a quantized synapse -> neuron block that states its input and output shapes
    (without [T, N]; every target's `QLayer` is one)."""

    input_shape: tuple[int, ...]
    output_shape: tuple[int, ...]

    @property
    def n_in(self) -> int:
        return int(np.prod(self.input_shape))

    @property
    def n_out(self) -> int:
        return int(np.prod(self.output_shape))


@dataclass(frozen=True)
class Block:
    """One synapse -> neuron block, with the reshape / pool nodes met since the previous block."""

    between: tuple[Named, ...]
    synapse: Named
    neuron: Named

    @property
    def input_node(self) -> str:
        """The first node of the block: where its input shape is read."""
        return self.between[0][0] if self.between else self.synapse[0]


@dataclass(frozen=True)
class Chain:
    """A validated graph as blocks, with every node's (input, output) shape and the plain metadata."""

    blocks: tuple[Block, ...]
    shapes: dict[str, tuple[Shape, Shape]]
    input_shape: Shape
    metadata: dict


def synapse_neuron_blocks(graph: nir.NIRGraph, target: str, neurons: tuple[str, ...],
                          between: tuple[str, ...] = ("Flatten",), hints: dict[str, str] | None = None) -> Chain:
    """Cut `graph` into blocks for `target` (its name in messages), which runs the neuron types
    `neurons` and accepts the node types `between` before a synapse. `hints` add advice to the
    error for a node type the target refuses."""
    shapes = nir_io.validate_graph(graph)
    chain = nir_io.layer_chain(graph)
    supported = ", ".join(SYNAPSE_TYPES + neurons + between)
    blocks: list[Block] = []
    pending: list[Named] = []
    synapse: Named | None = None
    for name in chain[1:]:
        node = graph.nodes[name]
        kind = type(node).__name__
        if isinstance(node, nir.Output):
            if synapse is not None or pending:
                last = synapse[0] if synapse is not None else pending[-1][0]
                raise TargetError(f"node {last!r} is not followed by a neuron layer; {target} layers end "
                                  f"with neurons before the Output")
            break
        if kind in between:
            if synapse is not None:
                raise TargetError(f"node {name!r} ({kind}) follows synapse {synapse[0]!r} without a neuron "
                                  f"between them; {target} layers are synapse -> neuron")
            pending.append((name, node))
        elif kind in SYNAPSE_TYPES:
            if synapse is not None:
                raise TargetError(f"node {name!r} ({kind}) follows synapse {synapse[0]!r} directly; "
                                  f"{target} needs a neuron layer between synapse layers")
            synapse = (name, node)
        elif kind in neurons:
            if synapse is None:
                raise TargetError(f"node {name!r} ({kind}) has no synapse layer before it")
            blocks.append(Block(between=tuple(pending), synapse=synapse, neuron=(name, node)))
            pending, synapse = [], None
        else:
            hint = (hints or {}).get(kind, "")
            raise TargetError(f"node {name!r} ({kind}) cannot run on {target} (supported: {supported}){hint}")
    if not blocks:
        raise TargetError(f"graph has no synapse + neuron layer for the {target} target")
    return Chain(blocks=tuple(blocks), shapes=shapes, input_shape=tuple(shapes[chain[0]][1]),
                 metadata=nir_io.graph_metadata(graph))


POOL_TYPES = ("SumPool2d", "AvgPool2d")


def foldable_pool(name: str, node: nir.NIRNode, in_shape: Shape, target: str) -> tuple[tuple[int, int], float]:
    """(kernel, weight scale) of a pool that folds into the synapse after it: kernel == stride, no
    padding, input divisible by the kernel; TargetError naming the pool otherwise."""
    kind = type(node).__name__
    kernel, stride = int_tuple(node.kernel_size, 2), int_tuple(node.stride, 2)
    padding = int_tuple(node.padding, 2)
    if kernel != stride or padding != (0, 0):
        raise TargetError(f"node {name!r} ({kind}): only pools with kernel == stride and no padding fold into "
                          f"the next layer on {target}; got kernel {list(kernel)}, stride {list(stride)}, "
                          f"padding {list(padding)}")
    if in_shape[1] % kernel[0] or in_shape[2] % kernel[1]:
        raise TargetError(f"node {name!r} ({kind}): input {list(in_shape)} is not divisible by the pool kernel "
                          f"{list(kernel)}; crop before pooling")
    return kernel, 1.0 if kind == "SumPool2d" else 1.0 / (kernel[0] * kernel[1])


def fold_pools(graph: nir.NIRGraph, target: str) -> nir.NIRGraph:
    """`graph` with every pool (kernel == stride, no padding) folded into the synapse after it.

    A pool of spikes sends counts, which a single-spike chip cannot carry between layers, but the
    synapse after it is linear, so W pool(s) = W' s with W' the weights repeated over each pool
    window (a conv: kernel k -> k p, stride and padding times p). Exact; the cost is a fan-in p^2
    times larger, which the target checks. The folded synapse's metadata `folded_pool` names the pool
    for those messages. TargetError naming the pool when it cannot fold.
    """
    shapes = nir_io.validate_graph(graph)
    chain = nir_io.layer_chain(graph)
    if not any(type(graph.nodes[n]).__name__ in POOL_TYPES for n in chain):
        return graph
    nodes = dict(graph.nodes)
    edges = [tuple(e) for e in graph.edges]
    for index, name in enumerate(chain):
        node = graph.nodes[name]
        kind = type(node).__name__
        if kind not in POOL_TYPES:
            continue
        in_shape = tuple(shapes[name][0])
        kernel, scale = foldable_pool(name, node, in_shape, target)
        rest = chain[index + 1:]
        flatten = rest[0] if rest and isinstance(graph.nodes[rest[0]], nir.Flatten) else None
        syn_name = rest[1 if flatten else 0] if len(rest) > (1 if flatten else 0) else None
        syn = graph.nodes.get(syn_name) if syn_name else None
        if type(syn).__name__ not in SYNAPSE_TYPES:
            raise TargetError(f"node {name!r} ({kind}) is followed by {syn_name!r} ({type(syn).__name__}), not by a "
                              f"synapse it could fold into; pooled spike counts are not spikes on {target} "
                              f"(put a Conv2d/Linear after the pool, or use a stride-2 convolution)")
        label = f"{kind} {name!r} ({kernel[0]}x{kernel[1]})"
        weight = np.asarray(syn.weight, np.float64) * scale
        if isinstance(syn, nir.Conv2d):
            if flatten:
                raise TargetError(f"node {flatten!r}: Flatten before a Conv2d is not supported")
            if int_tuple(syn.dilation, 2) != (1, 1):
                raise TargetError(f"node {syn_name!r}: cannot fold {label} into a dilated convolution")
            pad = nir_io.conv_padding(syn, tuple(shapes[syn_name][0][1:]))
            big = np.repeat(np.repeat(weight, kernel[0], axis=2), kernel[1], axis=3)
            s = int_tuple(syn.stride, 2)
            nodes[syn_name] = nir.Conv2d(
                input_shape=in_shape[1:], weight=big.astype(np.float32),
                stride=(s[0] * kernel[0], s[1] * kernel[1]), padding=(pad[0] * kernel[0], pad[1] * kernel[1]),
                dilation=1, groups=syn.groups, bias=np.asarray(syn.bias, np.float32), metadata={"folded_pool": label})
        else:
            c, h, w = (int(v) for v in shapes[name][1])
            wr = weight.reshape(weight.shape[0], c, h, w)
            big = np.repeat(np.repeat(wr, kernel[0], axis=2), kernel[1], axis=3).reshape(weight.shape[0], -1)
            bias = np.asarray(syn.bias, np.float32) if isinstance(syn, nir.Affine) else np.zeros(big.shape[0],
                                                                                                 np.float32)
            nodes[syn_name] = nir.Affine(weight=big.astype(np.float32), bias=bias, metadata={"folded_pool": label})
            if flatten:
                old = graph.nodes[flatten]
                nodes[flatten] = nir.Flatten(input_type={"input": np.asarray(in_shape)}, start_dim=old.start_dim,
                                             end_dim=old.end_dim)
            else:
                raise TargetError(f"node {syn_name!r}: a dense layer after {label} needs a Flatten between them")
        source = chain[index - 1]
        edges = [e for e in edges if name not in e] + [(source, rest[0])]
        del nodes[name]
    return nir.NIRGraph(nodes=nodes, edges=edges, metadata=dict(graph.metadata), type_check=False)
