"""Compiled (numba) kernel of one Loihi layer: event-driven synapses, CUBA neurons, counters.

The arithmetic is `simulator.neuron_steps`' (Lava's fixed point) per neuron:
x = wrap24(int32(int32(a << 6) + decay(u, fu))), v = max(decay(v, fv) + x + bias, 1 - 2^23), spike
where v > vth << 6, then v = 0. Where Lava's values stay inside int32 those int32 wraps are
identities, so one formula covers both of the reference's dtypes; u and v always fit int32 after a
step (u after the wraps, v below its threshold), so the state is int32. decay(x, f) =
sign(x f) (|x f| >> 12) is computed as trunc(x * (f / 4096)) in float64: x f < 2^53 and f / 4096 is
a power-of-two fraction, so the product is exact and truncation is Lava's rounding toward zero
(and, unlike an int64 multiply, it vectorises on AVX2).

A call runs a range of samples (threads take disjoint ranges of a batch), each sample's steps in turn. Each step the synapse scatters
the weights of that step's input spikes only, so the cost follows synaptic events: dense layers add
a weight row [n_out] per spike, conv layers keep their neurons channels-last ([Ho, Wo, Cout]) so that
a spike adds contiguous runs of Cout/groups weights. A layer's neurons live in its own order
("internal": channels-last for conv and 3-D input layers, as the mapping cuts them into cores);
the next layer reads its input in that order and `hw_targets.loihi.fast` converts to [C, H, W]
where spikes or traces leave the simulator. Alternatively the caller passes every step's
activation precomputed by dense products (`a_pre`, internal order) when the input is dense.

Counters are summed per step and sample as the spikes go: per input spike a row of `tin_*` (a CSR
matrix [n_in, J], rows in input order: e.g. synapses per core and message routes), per neuron its
group (core; groups are contiguous runs of the internal order, bounds `gbounds`) for active
updates and spikes.
"""

from __future__ import annotations

import numpy as np

try:
    import numba
except ImportError:            # the numpy reference path runs without it
    numba = None

UV = 1 << 23
DENSE, CONV, IDENTITY = 0, 1, 2


def available() -> bool:
    return numba is not None


if numba is not None:
    njit = numba.njit
    # Hot loops index with unsigned integers: numba then emits no negative-index wraparound, which
    # would keep LLVM from vectorising them.
    U = np.uint64

    @njit(inline="always", cache=True)
    def _spike_indices(row, idx):
        """Indices of the True entries of bool row [n] into idx, branch-free; skips empty 8-byte words."""
        n = U(row.shape[0])
        full = n // U(8)
        words = row[:full * U(8)].view(np.uint64)
        cnt = U(0)
        for wi in range(full):
            if words[wi] != 0:
                base = wi * U(8)
                for b in range(U(8)):
                    idx[cnt] = base + b
                    cnt += U(row[base + b])
        for i in range(full * U(8), n):
            idx[cnt] = i
            cnt += U(row[i])
        return cnt

    @njit(inline="always", cache=True)
    def _tally_inputs(idx, cnt, tin_ptr, tin_col, tin_val, tally):
        for p in range(cnt):
            i = idx[p]
            for j in range(U(tin_ptr[i]), U(tin_ptr[i + U(1)])):
                tally[U(tin_col[j])] += tin_val[j]

    @njit(inline="always", cache=True)
    def _scatter(kind, idx, cnt, acc, w, dest, gbase, ytab_ptr, ytab, xtab_ptr, xtab, dec_c, dec_y, dec_x, og,
                 cout):
        """acc += the weights of the input spikes idx[:cnt]."""
        if kind == IDENTITY:
            for p in range(cnt):
                acc[dest[idx[p]]] += 1
        elif kind == DENSE:
            n_out = U(acc.shape[0])
            zero = U(0)
            for p in range(cnt):
                i = idx[p]
                for m in range(n_out):
                    acc[m] += w[i, zero, zero, m]
        else:
            for p in range(cnt):
                i = idx[p]
                c = U(dec_c[i])                    # (channel, row, column) of input i from tables: no divisions
                y = U(dec_y[i])
                x = U(dec_x[i])
                base_o = gbase[c]
                x_first, x_last = xtab_ptr[x], xtab_ptr[x + U(1)]
                for pp in range(ytab_ptr[y], ytab_ptr[y + U(1)]):
                    ky = ytab[pp, U(0)]
                    row_base = ytab[pp, U(1)] + base_o
                    for q in range(x_first, x_last):
                        kx = xtab[q, U(0)]
                        base = row_base + xtab[q, U(1)]
                        for o in range(og):
                            acc[base + o] += w[c, ky, kx, o]

    @njit(nogil=True, cache=True)
    def run_layer(first, last, kind, delay, spikes_in, w, dest, gbase, ytab_ptr, ytab, xtab_ptr, xtab, dec_c, dec_y,
                  dec_x, og, cout, weight_exp, wraps, a_pre, acc_proto, cu, cv, vth, bias, bias_onset,
                  reset_interval, reset_offset, tin_ptr, tin_col, tin_val, gbounds, spikes_out, tin_acc, act_acc,
                  spk_acc, trace_u, trace_v):
        """Samples first..last-1 of one layer over all S steps: spikes_in bool [S, N, n_in] -> spikes_out
        bool [S, N, n_out]. Releases the GIL, so threads can run disjoint sample ranges of one batch.

        Counters (tin_acc [S, N, J], act_acc and spk_acc [S, N, G]) are summed when they have rows,
        traces (u and v after each step, int64 [S, N, n_out]) written when they have rows; both in
        the internal order. Index arguments are uint64, bias int32.
        """
        steps, n_in = spikes_in.shape[0], spikes_in.shape[2]
        n_out = U(acc_proto.shape[0])
        counting = act_acc.shape[0] > 0
        recording = trace_u.shape[0] > 0
        precomputed = a_pre.shape[0] > 0
        # without counters the neurons are one run
        bounds = gbounds if counting else np.array([0, n_out], np.uint64)
        n_bounds = bounds.shape[0]
        has_bias = False
        for m in range(n_out):
            if bias[m] != 0:
                has_bias = True
        floor = np.int32(1 - UV)
        for n in range(first, last):
            acc = np.zeros_like(acc_proto)
            u = np.zeros(n_out, np.int32)
            v = np.zeros(n_out, np.int32)
            idx = np.empty(n_in + 1, np.uint64)
            # While no input has reached the layer since its last reset, u and v are 0 and, without bias,
            # stay 0 with no spike (vth >= 0: `fast.unsupported`): such steps are skipped, as the leading
            # steps of every layer behind the delay chain are. Their outputs, counts and traces are the
            # zeros the arrays start with.
            quiet = True
            prev_cnt = U(0)
            for t in range(steps):
                cnt = _spike_indices(spikes_in[t, n], idx)
                if counting:
                    _tally_inputs(idx, cnt, tin_ptr, tin_col, tin_val, tin_acc[t, n])
                if precomputed:
                    acc[:] = a_pre[t, n]
                else:
                    if delay == 0:
                        acc[:] = 0
                        _scatter(kind, idx, cnt, acc, w, dest, gbase, ytab_ptr, ytab, xtab_ptr, xtab, dec_c, dec_y,
                                 dec_x, og, cout)
                    if kind == DENSE:
                        if weight_exp > 0:
                            for m in range(n_out):
                                acc[m] <<= weight_exp
                        elif weight_exp < 0:
                            for m in range(n_out):
                                acc[m] >>= -weight_exp
                    elif wraps:                    # Lava Conv: 24-bit signed wrap of the sum
                        for m in range(n_out):
                            acc[m] = ((acc[m] + UV) & (2 * UV - 1)) - UV
                if reset_interval > 0 and (t + 1) % reset_interval == reset_offset % reset_interval:
                    u[:] = 0
                    v[:] = 0
                    quiet = True
                bias_on = has_bias and t >= bias_onset
                arriving = precomputed or (cnt if delay == 0 else prev_cnt) > 0
                prev_cnt = cnt
                if quiet and not arriving and not bias_on:
                    if delay == 1 and not precomputed and t + 1 < steps and cnt > 0:
                        _scatter(kind, idx, cnt, acc, w, dest, gbase, ytab_ptr, ytab, xtab_ptr, xtab, dec_c, dec_y,
                                 dec_x, og, cout)           # acc is all zero here: next step's input
                    continue
                quiet = False
                on = np.int32(1 if bias_on else 0)
                s_row = spikes_out[t, n]
                # one pass per group (core) updates its neurons and counts their work and spikes, so the
                # counters cost no second sweep over the state
                for g in range(n_bounds - 1):
                    lo, hi = U(bounds[g]), U(bounds[g + U(1)])
                    c_act = np.int64(0)
                    c_spk = np.int64(0)
                    for m in range(lo, hi):
                        a, um, vm = np.int64(acc[m]), u[m], v[m]
                        c_act += (a | um | vm) != 0
                        x = np.int32(np.int32(a << 6) + np.int32(um * cu))
                        x = np.int32(x - 2 * UV) if x > UV else (np.int32(x + 2 * UV) if x <= -UV else x)
                        nv = max(np.int32(np.int32(vm * cv) + x + bias[m] * on), floor)
                        sp = nv > vth
                        s_row[m] = sp
                        c_spk += sp
                        v[m] = 0 if sp else nv
                        u[m] = x
                    if counting:
                        act_acc[t, n, g] += np.int64(hi - lo) if bias_on else c_act
                        spk_acc[t, n, g] += c_spk
                if recording:
                    for m in range(n_out):
                        trace_u[t, n, m] = u[m]
                        trace_v[t, n, m] = v[m]
                if delay == 1 and not precomputed and t + 1 < steps:
                    acc[:] = 0
                    _scatter(kind, idx, cnt, acc, w, dest, gbase, ytab_ptr, ytab, xtab_ptr, xtab, dec_c, dec_y,
                             dec_x, og, cout)
