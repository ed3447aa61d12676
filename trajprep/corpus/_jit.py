"""The compiled piece loop (imported only when numba is wanted; see :mod:`trajprep.corpus.kernel`)."""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic


@intrinsic
def _copy_word(typingctx, dst, dst_off, src, src_off):
    """``dst[dst_off : dst_off + 8] = src[src_off : src_off + 8]`` as one unaligned 64-bit move."""
    sig = types.void(dst, types.intp, src, types.intp)

    def codegen(context, builder, signature, args):
        d, do, s, so = args
        darr = context.make_array(signature.args[0])(context, builder, d)
        sarr = context.make_array(signature.args[2])(context, builder, s)
        word = ir.IntType(64).as_pointer()
        value = builder.load(builder.bitcast(builder.gep(sarr.data, [so]), word), align=1)
        builder.store(value, builder.bitcast(builder.gep(darr.data, [do]), word), align=1)
        return context.get_dummy_value()

    return sig, codegen


@njit(nogil=True, cache=True, boundscheck=False)
def write_rows(data1, start1, length1, data2, start2, length2, pattern, offset, empty, out, first_row, max_piece):  # pragma: no cover - compiled
    """Write rows ``first_row..`` into ``out`` while they fit; returns (next row, bytes written).

    Row ``r = i * A + a`` is the pieces ``pattern[a, c] + offset[i, c]`` for every column ``c``
    (``empty`` where ``offset[i, c] < 0``); ids below ``len(start1)`` are in pool 1, the rest in
    pool 2. Each piece is copied in whole 8-byte words, up to 7 bytes too many, which the next piece
    overwrites (pools and ``out`` carry 8 bytes of slack). A row's exact length is only summed when
    ``cols * max_piece`` bytes might not fit.
    """
    n_aug, cols = pattern.shape
    rows = offset.shape[0] * n_aug
    n1 = start1.shape[0]
    room = out.shape[0] - 8
    pos = 0
    for r in range(first_row, rows):
        i = r // n_aug
        a = r - i * n_aug
        if pos + cols * max_piece > room:
            need = 0
            for c in range(cols):
                o = offset[i, c]
                e = empty if o < 0 else pattern[a, c] + o
                need += length1[e] if e < n1 else length2[e - n1]
            if pos + need > room:
                return r, pos
        for c in range(cols):
            o = np.int64(offset[i, c])
            e = np.int64(empty) if o < 0 else np.int64(pattern[a, c]) + o
            if e < n1:
                s = np.int64(start1[e])
                n = np.int64(length1[e])
                k = 0
                while k < n:
                    _copy_word(out, pos + k, data1, s + k)
                    k += 8
            else:
                e -= n1
                s = np.int64(start2[e])
                n = np.int64(length2[e])
                k = 0
                while k < n:
                    _copy_word(out, pos + k, data2, s + k)
                    k += 8
            pos += n
    return rows, pos
