"""The compiled counting loop of ``tokenizer train``: hand-written LLVM IR, JIT-compiled with llvmlite
(as the exporter's piece loop, :mod:`trajprep.corpus._jit`). Imported only when it is wanted
(:class:`trajprep.tokenizer.counting.CompiledTable`); ``TRAJPREP_NO_JIT=1`` keeps the numpy path.

Why compiled: the numpy counter makes ~15 passes over every block (~115 MB/s per core), a tenth of
what the disk delivers. This loop touches each text byte once, so counting keeps up with a cold read.

Two functions, so that a block is either counted whole here or not at all (then the numpy/json path
counts it, with its typed errors):

- ``find_spans`` checks every line has the exporter's layout exactly as
  :func:`trajprep.tokenizer.corpus.fast_spans` does (the same eight last quotes, the same field names
  and separators; the caller has already refused blocks holding a backslash, tab, CR or NUL) and
  writes the four offsets of its prompt and answer text;
- ``count_spans`` splits those spans on spaces and counts every non-empty piece in an
  open-addressing table whose keys are exact: a piece of at most 16 bytes is its own key (two
  little-endian words, zero-padded; a piece holds no NUL), a longer one is compared byte for byte
  with its copy in an arena. Nothing is approximate.
"""

from __future__ import annotations

import ctypes

import numpy as np

from trajprep.llvm_jit import compile_ir

# Table slot, four i64: [word1, word2, length, count]; length 0 = free (pieces are never empty).
# A piece over 16 bytes keeps [its 64-bit hash, its offset in the arena, length, count].
SLOT_WORDS = 4
SLACK = 16  # readable bytes after a block's end: the loop loads whole 8-byte words

_IR = r"""
declare ptr @memchr(ptr, i32, i64)
declare ptr @memrchr(ptr, i32, i64)
declare i64 @llvm.cttz.i64(i64, i1)

define internal i1 @is(ptr %buf, i64 %i, i8 %c) alwaysinline {
  %p = getelementptr i8, ptr %buf, i64 %i
  %b = load i8, ptr %p
  %r = icmp eq i8 %b, %c
  ret i1 %r
}

define internal i64 @mask(i64 %n) alwaysinline {
  ; the low min(n, 8) bytes of a word
  %big = icmp uge i64 %n, 8
  %bits = shl i64 %n, 3
  %one = shl i64 1, %bits
  %m = sub i64 %one, 1
  %r = select i1 %big, i64 -1, i64 %m
  ret i64 %r
}

define internal i64 @load64(ptr %buf, i64 %i) alwaysinline {
  %p = getelementptr i8, ptr %buf, i64 %i
  %w = load i64, ptr %p, align 1
  ret i64 %w
}

; Position of the last quote in buf[lo, hi), or -1.
define internal i64 @last_quote(ptr %buf, i64 %lo, i64 %hi) alwaysinline {
  %p = getelementptr i8, ptr %buf, i64 %lo
  %n = sub i64 %hi, %lo
  %q = call ptr @memrchr(ptr %p, i32 34, i64 %n)
  %none = icmp eq ptr %q, null
  %qi = ptrtoint ptr %q to i64
  %bi = ptrtoint ptr %buf to i64
  %at = sub i64 %qi, %bi
  %r = select i1 %none, i64 -1, i64 %at
  ret i64 %r
}

; find_spans(buf, n, spans, max_lines) -> lines, or -1 when a line is not the exporter's layout.
; spans[4k .. 4k+3] = prompt start, prompt end, answer start, answer end of line k.
define i64 @find_spans(ptr %buf, i64 %n, ptr %spans, i64 %max) {
entry:
  br label %line

line:
  %pos = phi i64 [ 0, %entry ], [ %next, %good ]
  %k = phi i64 [ 0, %entry ], [ %k1, %good ]
  %more = icmp slt i64 %pos, %n
  br i1 %more, label %room, label %done

room:
  %full = icmp sge i64 %k, %max
  br i1 %full, label %bad, label %newline

newline:
  %p = getelementptr i8, ptr %buf, i64 %pos
  %rest = sub i64 %n, %pos
  %nlp = call ptr @memchr(ptr %p, i32 10, i64 %rest)
  %nonl = icmp eq ptr %nlp, null
  br i1 %nonl, label %bad, label %shape

shape:
  %nlpi = ptrtoint ptr %nlp to i64
  %bufi = ptrtoint ptr %buf to i64
  %nl = sub i64 %nlpi, %bufi
  ; the shortest such line: {"observation": "", "forecast": ""} (35 bytes)
  %len = sub i64 %nl, %pos
  %short = icmp slt i64 %len, 35
  br i1 %short, label %bad, label %ends

ends:
  %q0 = sub i64 %nl, 2
  %e1 = sub i64 %nl, 1
  %a0 = call i1 @is(ptr %buf, i64 %pos, i8 123)
  %a1 = call i1 @is(ptr %buf, i64 %e1, i8 125)
  %a2 = call i1 @is(ptr %buf, i64 %q0, i8 34)
  %a01 = and i1 %a0, %a1
  %a012 = and i1 %a01, %a2
  br i1 %a012, label %answer, label %bad

answer:
  %q1 = call i64 @last_quote(ptr %buf, i64 %pos, i64 %q0)
  %lo1 = add i64 %pos, 32
  %far1 = icmp slt i64 %q1, %lo1
  br i1 %far1, label %bad, label %answer_key

answer_key:
  ; ..."<prompt>", "forecast": "<answer>"}
  %b1 = sub i64 %q1, 1
  %b2 = sub i64 %q1, 2
  %q2 = sub i64 %q1, 3
  %q3 = sub i64 %q1, 12
  %b4 = sub i64 %q3, 1
  %b5 = sub i64 %q3, 2
  %q4 = sub i64 %q3, 3
  %c1 = call i1 @is(ptr %buf, i64 %b1, i8 32)
  %c2 = call i1 @is(ptr %buf, i64 %b2, i8 58)
  %c3 = call i1 @is(ptr %buf, i64 %q2, i8 34)
  %c4 = call i1 @is(ptr %buf, i64 %q3, i8 34)
  %c5 = call i1 @is(ptr %buf, i64 %b4, i8 32)
  %c6 = call i1 @is(ptr %buf, i64 %b5, i8 44)
  %c7 = call i1 @is(ptr %buf, i64 %q4, i8 34)
  %name_at = add i64 %q3, 1
  %name = call i64 @load64(ptr %buf, i64 %name_at)
  ; "forecast" as a little-endian word
  %c8 = icmp eq i64 %name, 8391157610253021030
  %d1 = and i1 %c1, %c2
  %d2 = and i1 %c3, %c4
  %d3 = and i1 %c5, %c6
  %d4 = and i1 %c7, %c8
  %d12 = and i1 %d1, %d2
  %d34 = and i1 %d3, %d4
  %d = and i1 %d12, %d34
  br i1 %d, label %prompt, label %bad

prompt:
  %q5 = call i64 @last_quote(ptr %buf, i64 %pos, i64 %q4)
  %lo5 = add i64 %pos, 16
  %far5 = icmp slt i64 %q5, %lo5
  br i1 %far5, label %bad, label %prompt_key

prompt_key:
  ; {... "observation": "<prompt>"
  %f1 = sub i64 %q5, 1
  %f2 = sub i64 %q5, 2
  %q6 = sub i64 %q5, 3
  %q7 = sub i64 %q5, 15
  %g1 = call i1 @is(ptr %buf, i64 %f1, i8 32)
  %g2 = call i1 @is(ptr %buf, i64 %f2, i8 58)
  %g3 = call i1 @is(ptr %buf, i64 %q6, i8 34)
  %g4 = call i1 @is(ptr %buf, i64 %q7, i8 34)
  %o_at = add i64 %q7, 1
  %o = call i64 @load64(ptr %buf, i64 %o_at)
  ; "observat"
  %g5 = icmp eq i64 %o, 8386114214840984175
  %i_at = add i64 %q7, 9
  %i_p = getelementptr i8, ptr %buf, i64 %i_at
  %i_w = load i24, ptr %i_p, align 1
  ; "ion"
  %g6 = icmp eq i24 %i_w, 7237481
  %h1 = and i1 %g1, %g2
  %h2 = and i1 %g3, %g4
  %h3 = and i1 %g5, %g6
  %h12 = and i1 %h1, %h2
  %h = and i1 %h12, %h3
  br i1 %h, label %good, label %bad

good:
  %base = mul i64 %k, 4
  %s0 = getelementptr i64, ptr %spans, i64 %base
  %ps = add i64 %q5, 1
  store i64 %ps, ptr %s0
  %s1 = getelementptr i64, ptr %s0, i64 1
  store i64 %q4, ptr %s1
  %s2 = getelementptr i64, ptr %s0, i64 2
  %as = add i64 %q1, 1
  store i64 %as, ptr %s2
  %s3 = getelementptr i64, ptr %s0, i64 3
  store i64 %q0, ptr %s3
  %next = add i64 %nl, 1
  %k1 = add i64 %k, 1
  br label %line

bad:
  ret i64 -1

done:
  ret i64 %k
}

define internal i64 @short_hash(i64 %w1, i64 %w2) alwaysinline {
  %a = mul i64 %w2, -4417276706812531889
  %b = xor i64 %a, %w1
  %c = mul i64 %b, -7046029254386353131
  ret i64 %c
}

; The hash of a piece over 16 bytes (never 0 is not needed: the length marks a used slot).
define internal i64 @long_hash(ptr %buf, i64 %s, i64 %len) alwaysinline {
entry:
  %h0 = mul i64 %len, -4417276706812531889
  br label %loop
loop:
  %o = phi i64 [ 0, %entry ], [ %o1, %loop ]
  %h = phi i64 [ %h0, %entry ], [ %h2, %loop ]
  %at = add i64 %s, %o
  %w = call i64 @load64(ptr %buf, i64 %at)
  %left = sub i64 %len, %o
  %m = call i64 @mask(i64 %left)
  %wm = and i64 %w, %m
  %h1 = xor i64 %h, %wm
  %h2 = mul i64 %h1, -7046029254386353131
  %o1 = add i64 %o, 8
  %more = icmp slt i64 %o1, %len
  br i1 %more, label %loop, label %out
out:
  %t = lshr i64 %h2, 29
  %r = xor i64 %h2, %t
  %r2 = mul i64 %r, -7046029254386353131
  ret i64 %r2
}

define internal i1 @same_bytes(ptr %a, ptr %b, i64 %n) alwaysinline {
entry:
  br label %loop
loop:
  %i = phi i64 [ 0, %entry ], [ %i1, %next ]
  %in = icmp slt i64 %i, %n
  br i1 %in, label %body, label %yes
body:
  %pa = getelementptr i8, ptr %a, i64 %i
  %pb = getelementptr i8, ptr %b, i64 %i
  %x = load i8, ptr %pa
  %y = load i8, ptr %pb
  %eq = icmp eq i8 %x, %y
  br i1 %eq, label %next, label %no
next:
  %i1 = add i64 %i, 1
  br label %loop
yes:
  ret i1 true
no:
  ret i1 false
}

; Count one piece buf[s, s+len) into the table. state: [used slots, arena bytes used, pieces, text bytes].
define internal void @count_piece(ptr noalias %buf, i64 %s, i64 %len, ptr noalias %table, i64 %bits, ptr noalias %arena, ptr noalias %state) alwaysinline {
entry:
  %w1r = call i64 @load64(ptr %buf, i64 %s)
  %m1 = call i64 @mask(i64 %len)
  %w1s = and i64 %w1r, %m1
  %long = icmp ugt i64 %len, 16
  br i1 %long, label %lkey, label %skey

skey:
  %over8 = icmp ugt i64 %len, 8
  %s8 = add i64 %s, 8
  %w2r = call i64 @load64(ptr %buf, i64 %s8)
  %l8 = sub i64 %len, 8
  %m2 = call i64 @mask(i64 %l8)
  %w2m = and i64 %w2r, %m2
  %w2s = select i1 %over8, i64 %w2m, i64 0
  %hs = call i64 @short_hash(i64 %w1s, i64 %w2s)
  br label %start

lkey:
  %hl = call i64 @long_hash(ptr %buf, i64 %s, i64 %len)
  br label %start

start:
  %key1 = phi i64 [ %w1s, %skey ], [ %hl, %lkey ]
  %key2 = phi i64 [ %w2s, %skey ], [ 0, %lkey ]
  %h = phi i64 [ %hs, %skey ], [ %hl, %lkey ]
  %shift = sub i64 64, %bits
  %slot0 = lshr i64 %h, %shift
  %one = shl i64 1, %bits
  %mask = sub i64 %one, 1
  br label %probe

probe:
  %slot = phi i64 [ %slot0, %start ], [ %slot1, %miss ]
  %sw = mul i64 %slot, 4
  %sp = getelementptr i64, ptr %table, i64 %sw
  %lp = getelementptr i64, ptr %sp, i64 2
  %slen = load i64, ptr %lp
  %free = icmp eq i64 %slen, 0
  br i1 %free, label %insert, label %check

check:
  %k1 = load i64, ptr %sp
  %k2p = getelementptr i64, ptr %sp, i64 1
  %k2 = load i64, ptr %k2p
  %same_len = icmp eq i64 %slen, %len
  %same1 = icmp eq i64 %k1, %key1
  %same_l1 = and i1 %same_len, %same1
  br i1 %same_l1, label %check2, label %miss

check2:
  br i1 %long, label %check_long, label %check_short

check_short:
  %same2 = icmp eq i64 %k2, %key2
  br i1 %same2, label %hit, label %miss

check_long:
  %stored = getelementptr i8, ptr %arena, i64 %k2
  %here = getelementptr i8, ptr %buf, i64 %s
  %eqb = call i1 @same_bytes(ptr %stored, ptr %here, i64 %len)
  br i1 %eqb, label %hit, label %miss

miss:
  %slot_n = add i64 %slot, 1
  %slot1 = and i64 %slot_n, %mask
  br label %probe

hit:
  %cp = getelementptr i64, ptr %sp, i64 3
  %c = load i64, ptr %cp
  %c1 = add i64 %c, 1
  store i64 %c1, ptr %cp
  br label %out

insert:
  store i64 %key1, ptr %sp
  store i64 %len, ptr %lp
  %icp = getelementptr i64, ptr %sp, i64 3
  store i64 1, ptr %icp
  %up = getelementptr i64, ptr %state, i64 0
  %u = load i64, ptr %up
  %u1 = add i64 %u, 1
  store i64 %u1, ptr %up
  %ik2p = getelementptr i64, ptr %sp, i64 1
  br i1 %long, label %insert_long, label %insert_short

insert_short:
  store i64 %key2, ptr %ik2p
  br label %out

insert_long:
  %ap = getelementptr i64, ptr %state, i64 1
  %a = load i64, ptr %ap
  store i64 %a, ptr %ik2p
  %dst = getelementptr i8, ptr %arena, i64 %a
  %src = getelementptr i8, ptr %buf, i64 %s
  call void @llvm.memcpy.p0.p0.i64(ptr %dst, ptr %src, i64 %len, i1 false)
  %a1 = add i64 %a, %len
  store i64 %a1, ptr %ap
  br label %out

out:
  ret void
}

declare void @llvm.memcpy.p0.p0.i64(ptr, ptr, i64, i1)

; Count a piece of 1..7 bytes whose key word is ``key`` (word2 0): count_piece's short case, minus
; the loads and masks.
define internal void @count_short(i64 %key, i64 %len, ptr noalias %table, i64 %bits, ptr noalias %state) alwaysinline {
entry:
  %h = mul i64 %key, -7046029254386353131
  %shift = sub i64 64, %bits
  %slot0 = lshr i64 %h, %shift
  %one = shl i64 1, %bits
  %mask = sub i64 %one, 1
  br label %probe

probe:
  %slot = phi i64 [ %slot0, %entry ], [ %slot1, %miss ]
  %sw = mul i64 %slot, 4
  %sp = getelementptr i64, ptr %table, i64 %sw
  %lp = getelementptr i64, ptr %sp, i64 2
  %slen = load i64, ptr %lp
  %k1 = load i64, ptr %sp
  %same_len = icmp eq i64 %slen, %len
  %same1 = icmp eq i64 %k1, %key
  %same = and i1 %same_len, %same1
  br i1 %same, label %hit, label %other

other:
  %free = icmp eq i64 %slen, 0
  br i1 %free, label %insert, label %miss

miss:
  %slot_n = add i64 %slot, 1
  %slot1 = and i64 %slot_n, %mask
  br label %probe

hit:
  %cp = getelementptr i64, ptr %sp, i64 3
  %c = load i64, ptr %cp
  %c1 = add i64 %c, 1
  store i64 %c1, ptr %cp
  ret void

insert:
  store i64 %key, ptr %sp
  %k2p = getelementptr i64, ptr %sp, i64 1
  store i64 0, ptr %k2p
  store i64 %len, ptr %lp
  %icp = getelementptr i64, ptr %sp, i64 3
  store i64 1, ptr %icp
  %up = getelementptr i64, ptr %state, i64 0
  %u = load i64, ptr %up
  %u1 = add i64 %u, 1
  store i64 %u1, ptr %up
  ret void
}

; The space-delimited pieces of buf[s, e) (empty ones skipped); returns how many were counted.
define internal i64 @count_span(ptr noalias %buf, i64 %s, i64 %e, ptr noalias %table, i64 %bits, ptr noalias %arena, ptr noalias %state) alwaysinline {
entry:
  br label %next

next:
  ; i: where a piece may start (the byte after a space); a space right there is an empty piece
  %i = phi i64 [ %s, %entry ], [ %after, %step ]
  %np = phi i64 [ 0, %entry ], [ %np1, %step ]
  %inside = icmp slt i64 %i, %e
  br i1 %inside, label %find, label %out

find:
  ; eight bytes at a time: the lowest byte of w equal to a space (exact for the first one)
  %j = phi i64 [ %i, %next ], [ %j8, %word_more ]
  %w = call i64 @load64(ptr %buf, i64 %j)
  %x = xor i64 %w, 2314885530818453536
  %xm = sub i64 %x, 72340172838076673
  %nx = xor i64 %x, -1
  %t0 = and i64 %xm, %nx
  %t = and i64 %t0, -9187201950435737472
  %none = icmp eq i64 %t, 0
  br i1 %none, label %word_next, label %hit

word_next:
  %j8 = add i64 %j, 8
  %past = icmp sge i64 %j8, %e
  br i1 %past, label %at_end, label %word_more

word_more:
  br label %find

hit:
  %tz = call i64 @llvm.cttz.i64(i64 %t, i1 true)
  %byte = lshr i64 %tz, 3
  %found = add i64 %j, %byte
  ; most pieces (numbers, words) end inside the word they start in: the key is that word below
  ; the space, taken from the search itself (the same key count_piece makes: word2 0)
  %first = icmp eq i64 %j, %i
  %before_e = icmp slt i64 %found, %e
  %quick = and i1 %first, %before_e
  br i1 %quick, label %short, label %clamp

short:
  %sempty = icmp eq i64 %byte, 0
  br i1 %sempty, label %step, label %short_count

short_count:
  %neg = sub i64 0, %t
  %lowbit = and i64 %t, %neg
  %below = lshr i64 %lowbit, 7
  %keep = sub i64 %below, 1
  %key = and i64 %w, %keep
  call void @count_short(i64 %key, i64 %byte, ptr %table, i64 %bits, ptr %state)
  br label %step

clamp:
  %beyond = icmp sgt i64 %found, %e
  %fend = select i1 %beyond, i64 %e, i64 %found
  br label %ended

at_end:
  br label %ended

ended:
  %end = phi i64 [ %fend, %clamp ], [ %e, %at_end ]
  %len = sub i64 %end, %i
  %empty = icmp eq i64 %len, 0
  br i1 %empty, label %step, label %count

count:
  call void @count_piece(ptr %buf, i64 %i, i64 %len, ptr %table, i64 %bits, ptr %arena, ptr %state)
  br label %step

step:
  %got = phi i64 [ 0, %ended ], [ 1, %count ], [ 0, %short ], [ 1, %short_count ]
  %stop = phi i64 [ %end, %ended ], [ %end, %count ], [ %found, %short ], [ %found, %short_count ]
  %np1 = add i64 %np, %got
  %after = add i64 %stop, 1
  br label %next

out:
  ret i64 %np
}

; count_spans(buf, spans, first, lines, table, bits, arena, arena_cap, max_used, state) -> next line
; Stops before a line that could overfill the table (more than max_used slots) or the arena.
define i64 @count_spans(ptr noalias %buf, ptr noalias %spans, i64 %first, i64 %lines, ptr noalias %table, i64 %bits,
                        ptr noalias %arena, i64 %arena_cap, i64 %max_used, ptr noalias %state) {
entry:
  br label %line

line:
  %k = phi i64 [ %first, %entry ], [ %k1, %body ]
  %more = icmp slt i64 %k, %lines
  br i1 %more, label %fits, label %done

fits:
  %base = mul i64 %k, 4
  %sp0 = getelementptr i64, ptr %spans, i64 %base
  %ps = load i64, ptr %sp0
  %sp1 = getelementptr i64, ptr %sp0, i64 1
  %pe = load i64, ptr %sp1
  %sp2 = getelementptr i64, ptr %sp0, i64 2
  %as = load i64, ptr %sp2
  %sp3 = getelementptr i64, ptr %sp0, i64 3
  %ae = load i64, ptr %sp3
  %pl = sub i64 %pe, %ps
  %al = sub i64 %ae, %as
  %need = add i64 %pl, %al
  %up = getelementptr i64, ptr %state, i64 0
  %used = load i64, ptr %up
  %ap = getelementptr i64, ptr %state, i64 1
  %aused = load i64, ptr %ap
  %u_after = add i64 %used, %need
  %a_after = add i64 %aused, %need
  %u_over = icmp sgt i64 %u_after, %max_used
  %a_over = icmp sgt i64 %a_after, %arena_cap
  %over = or i1 %u_over, %a_over
  br i1 %over, label %done, label %body

body:
  %n1 = call i64 @count_span(ptr %buf, i64 %ps, i64 %pe, ptr %table, i64 %bits, ptr %arena, ptr %state)
  %n2 = call i64 @count_span(ptr %buf, i64 %as, i64 %ae, ptr %table, i64 %bits, ptr %arena, ptr %state)
  %pcp = getelementptr i64, ptr %state, i64 2
  %pc = load i64, ptr %pcp
  %pc1 = add i64 %pc, %n1
  %pc2 = add i64 %pc1, %n2
  store i64 %pc2, ptr %pcp
  %tp = getelementptr i64, ptr %state, i64 3
  %tb = load i64, ptr %tp
  %tb1 = add i64 %tb, %need
  store i64 %tb1, ptr %tp
  %k1 = add i64 %k, 1
  br label %line

done:
  ret i64 %k
}

; rehash(old, old_slots, new, new_bits): move every used slot into an empty table of 2**new_bits.
define void @rehash(ptr %old, i64 %n, ptr %new, i64 %bits) {
entry:
  %shift = sub i64 64, %bits
  %one = shl i64 1, %bits
  %mask = sub i64 %one, 1
  br label %loop

loop:
  %i = phi i64 [ 0, %entry ], [ %i1, %next ]
  %more = icmp slt i64 %i, %n
  br i1 %more, label %body, label %done

body:
  %ow = mul i64 %i, 4
  %op = getelementptr i64, ptr %old, i64 %ow
  %olp = getelementptr i64, ptr %op, i64 2
  %len = load i64, ptr %olp
  %used = icmp ne i64 %len, 0
  br i1 %used, label %move, label %next

move:
  %w1 = load i64, ptr %op
  %ow2p = getelementptr i64, ptr %op, i64 1
  %w2 = load i64, ptr %ow2p
  %long = icmp ugt i64 %len, 16
  %hs = call i64 @short_hash(i64 %w1, i64 %w2)
  %h = select i1 %long, i64 %w1, i64 %hs
  %slot0 = lshr i64 %h, %shift
  br label %probe

probe:
  %slot = phi i64 [ %slot0, %move ], [ %slot1, %taken ]
  %nw = mul i64 %slot, 4
  %np = getelementptr i64, ptr %new, i64 %nw
  %nlp = getelementptr i64, ptr %np, i64 2
  %nlen = load i64, ptr %nlp
  %free = icmp eq i64 %nlen, 0
  br i1 %free, label %put, label %taken

taken:
  %slot_n = add i64 %slot, 1
  %slot1 = and i64 %slot_n, %mask
  br label %probe

put:
  call void @llvm.memcpy.p0.p0.i64(ptr %np, ptr %op, i64 32, i1 false)
  br label %next

next:
  %i1 = add i64 %i, 1
  br label %loop

done:
  ret void
}
"""

_P = ctypes.c_void_p
_I64 = ctypes.c_int64
_FIND = ctypes.CFUNCTYPE(_I64, _P, _I64, _P, _I64)
_COUNT = ctypes.CFUNCTYPE(_I64, _P, _P, _I64, _I64, _P, _I64, _P, _I64, _I64, _P)
_REHASH = ctypes.CFUNCTYPE(None, _P, _I64, _P, _I64)


def _compile() -> tuple[object, object, object, object]:
    """(engine, find_spans, count_spans, rehash): the engine owns the machine code and must outlive them."""
    engine = compile_ir(_IR, libc_symbols=("memchr", "memrchr"))
    return (
        engine,
        _FIND(engine.get_function_address("find_spans")),
        _COUNT(engine.get_function_address("count_spans")),
        _REHASH(engine.get_function_address("rehash")),
    )


_ENGINE, _FIND_SPANS, _COUNT_SPANS, _REHASH_FN = _compile()


def find_spans(block: np.ndarray, n: int, spans: np.ndarray) -> int:
    """Prompt/answer offsets of the ``n``-byte block of whole lines (``block`` holds ``SLACK`` more
    readable bytes) into ``spans`` (lines, 4) int64; the number of lines, or -1 if one is not the
    exporter's layout."""
    if block.dtype != np.uint8 or block.shape[0] < n + SLACK or spans.dtype != np.int64 or not spans.flags.c_contiguous:
        raise ValueError("find_spans needs a uint8 block with slack and a C-contiguous int64 (lines, 4) array")
    return int(_FIND_SPANS(block.ctypes.data, n, spans.ctypes.data, spans.shape[0]))


def count_spans(block: np.ndarray, spans: np.ndarray, first: int, lines: int, table: np.ndarray, bits: int,
                arena: np.ndarray, max_used: int, state: np.ndarray) -> int:
    """Count the pieces of lines ``first..lines`` of ``spans``; returns the line it stopped before
    (``lines`` when done; earlier when the table or arena needs to grow first)."""
    if table.shape != (1 << bits, SLOT_WORDS) or table.dtype != np.int64 or arena.dtype != np.uint8 or state.shape != (4,):
        raise ValueError("count_spans: table, arena or state of the wrong shape")
    return int(_COUNT_SPANS(block.ctypes.data, spans.ctypes.data, first, lines, table.ctypes.data, bits,
                            arena.ctypes.data, arena.shape[0], max_used, state.ctypes.data))


def rehash(old: np.ndarray, new: np.ndarray, new_bits: int) -> None:
    """Move every used slot of ``old`` into the empty table ``new`` of ``2**new_bits`` slots."""
    if new.shape != (1 << new_bits, SLOT_WORDS) or new.dtype != np.int64 or old.dtype != np.int64:
        raise ValueError("rehash: tables of the wrong shape")
    _REHASH_FN(old.ctypes.data, old.shape[0], new.ctypes.data, new_bits)


_LIBC = ctypes.CDLL(None)
_LIBC.memchr.restype = ctypes.c_void_p
_LIBC.memchr.argtypes = (ctypes.c_void_p, ctypes.c_int, ctypes.c_size_t)
_LIBC.memrchr.restype = ctypes.c_void_p
_LIBC.memrchr.argtypes = (ctypes.c_void_p, ctypes.c_int, ctypes.c_size_t)


def find_byte(block: np.ndarray, start: int, stop: int, byte: int, last: bool = False) -> int:
    """Index of the first (``last``: the last) ``byte`` in ``block[start:stop]``, or -1 (libc's memchr/memrchr)."""
    if stop <= start:
        return -1
    base = block.ctypes.data
    hit = (_LIBC.memrchr if last else _LIBC.memchr)(base + start, byte, stop - start)
    return -1 if hit is None else int(hit - base)
