"""JIT-compile a module of hand-written LLVM IR with llvmlite: the one compile step of trajprep's two
compiled loops (the export's piece copy, ``trajprep/corpus/_jit.py``; the tokenizer's piece counter,
``trajprep/tokenizer/_jit.py``)."""

from __future__ import annotations

import ctypes
from collections.abc import Iterable

import llvmlite.binding as llvm


def compile_ir(ir: str, libc_symbols: Iterable[str] = ()) -> object:
    """The finalised MCJIT engine of ``ir`` (verified, optimised at -O3). ``libc_symbols`` are
    resolved explicitly from the C library (MCJIT's own lookup of them is platform-dependent). The
    engine owns the machine code: keep it alive as long as any function address taken from it."""
    llvm.initialize_native_target()
    llvm.initialize_native_asmprinter()
    libc = ctypes.CDLL(None)
    for name in libc_symbols:
        llvm.add_symbol(name, ctypes.cast(getattr(libc, name), ctypes.c_void_p).value)
    module = llvm.parse_assembly(ir)
    module.verify()
    machine = llvm.Target.from_default_triple().create_target_machine(opt=3)
    if hasattr(llvm, "create_pass_builder"):  # llvmlite >= 0.44; older ones still get codegen at -O3
        passes = llvm.create_pass_builder(machine, llvm.PipelineTuningOptions(speed_level=3))
        passes.getModulePassManager().run(module, passes)
    engine = llvm.create_mcjit_compiler(module, machine)
    engine.finalize_object()
    return engine
