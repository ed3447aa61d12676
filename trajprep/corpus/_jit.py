"""The compiled piece loop: hand-written LLVM IR, JIT-compiled with llvmlite (see :mod:`trajprep.corpus.kernel`).

llvmlite is numba's code generator; using it directly costs ~0.2 s at start-up (import and
compile), where numba's dispatcher needs ~1 s to import itself and load a cached function (its
typing and lowering registries are initialised first), which dominated a val/test file. Imported
only when the compiled loop is wanted.
"""

from __future__ import annotations

import ctypes

import numpy as np

from trajprep.llvm_jit import compile_ir


# write_rows(data1, start1, length1, n1, data2, start2, length2, pattern, n_aug, cols, offset, n_off,
#            block, blocks, empty, out, room, first_row, max_piece, written*) -> next row
#
# Row r = i * n_aug + a is the pieces pattern[a, c] + offset[i, block[c]] for every column c
# (``empty`` where that offset is < 0); ids below n1 are in pool 1, the rest in pool 2. Each piece
# is copied as one unaligned 16-byte block (most pieces are shorter: no branch on the length), then
# in 8-byte words if longer, up to 15 bytes too many, which the next piece overwrites (pools and
# ``out`` carry 16 bytes of slack). A row's exact length is only summed when ``cols * max_piece``
# bytes might not fit in ``room``.
_IR = r"""
define internal void @piece(i8* %d1, i32* %s1, i32* %l1, i64 %n1, i8* %d2, i32* %s2, i32* %l2,
                            i32* %pat, i32* %off, i32* %blk, i64 %c, i32 %empty, i8** %src, i64* %len) alwaysinline {
entry:
  %bp = getelementptr i32, i32* %blk, i64 %c
  %b32 = load i32, i32* %bp
  %b = sext i32 %b32 to i64
  %op = getelementptr i32, i32* %off, i64 %b
  %o32 = load i32, i32* %op
  %pp = getelementptr i32, i32* %pat, i64 %c
  %p32 = load i32, i32* %pp
  %o = sext i32 %o32 to i64
  %p = sext i32 %p32 to i64
  %e0 = add i64 %p, %o
  %neg = icmp slt i32 %o32, 0
  %em = sext i32 %empty to i64
  %e = select i1 %neg, i64 %em, i64 %e0
  %in1 = icmp slt i64 %e, %n1
  %e2 = sub i64 %e, %n1
  %idx = select i1 %in1, i64 %e, i64 %e2
  %sb = select i1 %in1, i32* %s1, i32* %s2
  %lb = select i1 %in1, i32* %l1, i32* %l2
  %db = select i1 %in1, i8* %d1, i8* %d2
  %sp = getelementptr i32, i32* %sb, i64 %idx
  %lp = getelementptr i32, i32* %lb, i64 %idx
  %s32 = load i32, i32* %sp
  %l32 = load i32, i32* %lp
  %s = sext i32 %s32 to i64
  %l = sext i32 %l32 to i64
  %at = getelementptr i8, i8* %db, i64 %s
  store i8* %at, i8** %src
  store i64 %l, i64* %len
  ret void
}

define i64 @write_rows(i8* %d1, i32* %s1, i32* %l1, i64 %n1, i8* %d2, i32* %s2, i32* %l2,
                       i32* %pattern, i64 %n_aug, i64 %cols, i32* %offset, i64 %n_off,
                       i32* %block, i64 %blocks, i32 %empty,
                       i8* %out, i64 %room, i64 %first_row, i64 %max_piece, i64* %written) {
entry:
  %srcv = alloca i8*
  %lenv = alloca i64
  %rows = mul i64 %n_off, %n_aug
  %worst = mul i64 %cols, %max_piece
  br label %row

row:
  %r = phi i64 [ %first_row, %entry ], [ %r1, %row_done ]
  %pos = phi i64 [ 0, %entry ], [ %pos_end, %row_done ]
  %more = icmp slt i64 %r, %rows
  br i1 %more, label %row_body, label %finish

row_body:
  %i = sdiv i64 %r, %n_aug
  %ia = mul i64 %i, %n_aug
  %a = sub i64 %r, %ia
  %ioff = mul i64 %i, %blocks
  %aoff = mul i64 %a, %cols
  %offrow = getelementptr i32, i32* %offset, i64 %ioff
  %patrow = getelementptr i32, i32* %pattern, i64 %aoff
  %reach = add i64 %pos, %worst
  %tight = icmp sgt i64 %reach, %room
  br i1 %tight, label %need, label %copy

need:
  %nc = phi i64 [ 0, %row_body ], [ %nc1, %need ]
  %acc = phi i64 [ 0, %row_body ], [ %acc1, %need ]
  call void @piece(i8* %d1, i32* %s1, i32* %l1, i64 %n1, i8* %d2, i32* %s2, i32* %l2,
                   i32* %patrow, i32* %offrow, i32* %block, i64 %nc, i32 %empty, i8** %srcv, i64* %lenv)
  %nl = load i64, i64* %lenv
  %acc1 = add i64 %acc, %nl
  %nc1 = add i64 %nc, 1
  %nmore = icmp slt i64 %nc1, %cols
  br i1 %nmore, label %need, label %need_done

need_done:
  %fit_end = add i64 %pos, %acc1
  %over = icmp sgt i64 %fit_end, %room
  br i1 %over, label %finish, label %copy

copy:
  %c = phi i64 [ 0, %row_body ], [ 0, %need_done ], [ %c1, %word_done ]
  %cpos = phi i64 [ %pos, %row_body ], [ %pos, %need_done ], [ %cpos1, %word_done ]
  %cin = icmp slt i64 %c, %cols
  br i1 %cin, label %copy_body, label %row_done

copy_body:
  call void @piece(i8* %d1, i32* %s1, i32* %l1, i64 %n1, i8* %d2, i32* %s2, i32* %l2,
                   i32* %patrow, i32* %offrow, i32* %block, i64 %c, i32 %empty, i8** %srcv, i64* %lenv)
  %src = load i8*, i8** %srcv
  %n = load i64, i64* %lenv
  %dst = getelementptr i8, i8* %out, i64 %cpos
  %s16 = bitcast i8* %src to <16 x i8>*
  %d16 = bitcast i8* %dst to <16 x i8>*
  %v16 = load <16 x i8>, <16 x i8>* %s16, align 1
  store <16 x i8> %v16, <16 x i8>* %d16, align 1
  br label %word

word:
  %k = phi i64 [ 16, %copy_body ], [ %k1, %word_body ]
  %kin = icmp slt i64 %k, %n
  br i1 %kin, label %word_body, label %word_done

word_body:
  %sa = getelementptr i8, i8* %src, i64 %k
  %da = getelementptr i8, i8* %dst, i64 %k
  %sw = bitcast i8* %sa to i64*
  %dw = bitcast i8* %da to i64*
  %v = load i64, i64* %sw, align 1
  store i64 %v, i64* %dw, align 1
  %k1 = add i64 %k, 8
  br label %word

word_done:
  %cpos1 = add i64 %cpos, %n
  %c1 = add i64 %c, 1
  br label %copy

row_done:
  %pos_end = phi i64 [ %cpos, %copy ]
  %r1 = add i64 %r, 1
  br label %row

finish:
  %rf = phi i64 [ %r, %row ], [ %r, %need_done ]
  %pf = phi i64 [ %pos, %row ], [ %pos, %need_done ]
  store i64 %pf, i64* %written
  ret i64 %rf
}
"""

_P = ctypes.c_void_p
_I64 = ctypes.c_int64
_SIGNATURE = ctypes.CFUNCTYPE(_I64, _P, _P, _P, _I64, _P, _P, _P, _P, _I64, _I64, _P, _I64, _P, _I64, ctypes.c_int32, _P, _I64, _I64, _I64, _P)


def _compile() -> tuple[object, object]:
    """(engine, function): the engine owns the machine code and must outlive the function."""
    engine = compile_ir(_IR)
    return engine, _SIGNATURE(engine.get_function_address("write_rows"))


_ENGINE, _WRITE_ROWS = _compile()


def _address(array: np.ndarray, dtype: type) -> int:
    if array.dtype != dtype or not array.flags.c_contiguous:
        raise TypeError(f"the piece loop needs C-contiguous {np.dtype(dtype)} arrays (got {array.dtype})")
    return array.ctypes.data


def write_rows(data1, start1, length1, data2, start2, length2, pattern, offset, block, empty, out, room, first_row, max_piece) -> tuple[int, int]:
    """Write rows ``first_row..`` into ``out[:room]`` while they fit; returns (next row, bytes written).

    Pools ``data*`` (uint8, with slack after their data: the loop copies whole 16-byte blocks),
    ``start*`` / ``length*`` (int32), ``pattern`` (A, K), ``offset`` (n, B) and ``block`` (K,) int32;
    ``out`` uint8 with the same slack after ``room``. The caller (:class:`~trajprep.corpus.kernel.
    PieceKernel`) has checked that every piece id is in range.
    """
    written = ctypes.c_int64(0)
    n_aug, cols = pattern.shape
    if block.shape != (cols,) or offset.ndim != 2 or (cols and int(block.max()) >= offset.shape[1]) or (cols and int(block.min()) < 0):
        raise ValueError("the block of every column must be a column of offset")
    row = _WRITE_ROWS(
        _address(data1, np.uint8), _address(start1, np.int32), _address(length1, np.int32), start1.shape[0],
        _address(data2, np.uint8), _address(start2, np.int32), _address(length2, np.int32),
        _address(pattern, np.int32), n_aug, cols, _address(offset, np.int32), offset.shape[0],
        _address(block, np.int32), offset.shape[1], int(empty),
        _address(out, np.uint8), int(room), int(first_row), int(max_piece), ctypes.addressof(written),
    )
    return int(row), int(written.value)
